"""capri-gym: the Capri flexible-joint robot as a benchmark."""

__version__ = "0.1.0"
