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
from capri_gym.artefacts.profiles import get_profile, profile_names

__all__ = [
    "ArtefactConfig", "Encoders", "Potentiometer", "VelocityEstimator", "Tachometers", "DAC",
    "Mismatch", "streams", "get_profile", "profile_names",
]
