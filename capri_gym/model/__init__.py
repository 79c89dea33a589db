"""Plant model of the Capri arm: parameters, closed-form dynamics, energy."""

from capri_gym.model.dynamics import (
    Friction,
    accelerations,
    coriolis_matrix,
    energy,
    flexible_mode,
    inertia_matrix,
    inverse_dynamics,
    plant_array,
)
from capri_gym.model.params import VARIANTS, PlantParams, reflected_inertias

__all__ = [
    "PlantParams", "VARIANTS", "reflected_inertias", "Friction", "plant_array",
    "accelerations", "energy", "inertia_matrix", "coriolis_matrix", "flexible_mode",
    "inverse_dynamics",
]
