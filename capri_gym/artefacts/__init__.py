"""Sensor and actuator artefacts of the Capri rig (capri-artefacts.md)."""

from capri_gym.artefacts.config import (
    DAC,
    ArtefactConfig,
    Encoders,
    Mismatch,
    Potentiometer,
    Tachometers,
    VelocityEstimator,
    streams,
)

__all__ = [
    "ArtefactConfig", "Encoders", "Potentiometer", "VelocityEstimator", "Tachometers", "DAC",
    "Mismatch", "streams",
]
