"""The controllers: compiled laws, gain specifications, the registry, configured policies.

The registry (:mod:`capri_gym.controllers.registry`) holds one row per controller (the
paper's seven at import, more through :func:`register_controller`); ``get_controller(name,
**options)`` returns a :class:`Controller`, whose compiled law runs in the simulation core
(:mod:`capri_gym.controllers.dispatch`) and, called from Python, as a policy
``controller(t, measurement, reference) -> torque``.
"""

from capri_gym.controllers.base import CONTROLLER_NAMES, Controller, get_controller
from capri_gym.controllers.registry import (
    ControllerEntry,
    controller_entry,
    controller_names,
    gain_spec,
    register_controller,
    reported_controllers,
    unregister_controller,
)
from capri_gym.controllers.spec import Gain, GainSpec

__all__ = [
    "Controller", "get_controller", "controller_names", "CONTROLLER_NAMES", "Gain", "GainSpec",
    "gain_spec", "register_controller", "unregister_controller", "controller_entry", "ControllerEntry",
    "reported_controllers",
]
