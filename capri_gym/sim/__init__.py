"""The simulation core and its batched front end."""

from capri_gym.sim.batch import BatchResult, SimConfig, open_loop, run_batch

__all__ = ["SimConfig", "BatchResult", "run_batch", "open_loop"]
