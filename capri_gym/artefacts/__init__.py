"""Sensor and actuator artefacts of the Capri rig (capri-artefacts.md)."""

from capri_gym.artefacts.chain import actuate_sequence, measure_sequence
from capri_gym.artefacts.config import (
    DAC,
    ArtefactConfig,
    Encoders,
    Mismatch,
    Potentiometer,
    Tachometers,
    VelocityEstimator,
    noise_blocks,
    streams,
)
from capri_gym.artefacts.profiles import (
    add_artefact_arguments,
    artefacts_from_args,
    get_profile,
    parse_overrides,
    profile_names,
)

__all__ = [
    "ArtefactConfig", "Encoders", "Potentiometer", "VelocityEstimator", "Tachometers", "DAC",
    "Mismatch", "streams", "noise_blocks", "get_profile", "profile_names", "parse_overrides",
    "add_artefact_arguments", "artefacts_from_args", "measure_sequence", "actuate_sequence",
]
