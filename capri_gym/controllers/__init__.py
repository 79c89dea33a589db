"""The seven controllers of the paper: gain specifications, configured policies, registry.

``get_controller(name, **options)`` returns a :class:`Controller`; its compiled law runs in
the simulation core (:mod:`capri_gym.controllers.laws`) and, called from Python, as a policy
``controller(t, measurement, reference) -> torque``.
"""

from capri_gym.controllers.base import CIDS, CONTROLLER_NAMES, OPTIONS, Controller
from capri_gym.controllers.registry import controller_names, get_controller
from capri_gym.controllers.spec import Gain, GainSpec, gain_spec

__all__ = [
    "Controller", "get_controller", "controller_names", "CONTROLLER_NAMES", "CIDS", "OPTIONS",
    "Gain", "GainSpec", "gain_spec",
]
