"""capri-gym: the Capri flexible-joint robot as a benchmark.

The package face is lazy (PEP 562): ``capri_gym.rollout``, ``rollout_batch``,
``get_controller``, ``ControllerPolicy`` and ``Scenario`` load their modules on first use, so that
``import capri_gym.model`` loads neither gymnasium nor the simulation core. The Gymnasium env
``capri_gym/CapriArm-v0`` is registered as soon as both capri_gym and gymnasium are imported,
in either order (:mod:`capri_gym.env.registration`).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

__version__ = "0.1.0"

from capri_gym import _numba_cache  # noqa: E402

_numba_cache.configure()  # before any module with compiled kernels is imported

from capri_gym.env.registration import register_when_gymnasium_is_imported  # noqa: E402

register_when_gymnasium_is_imported()

_LAZY = {
    "get_controller": "capri_gym.controllers",
    "rollout": "capri_gym.rollout",
    "rollout_batch": "capri_gym.rollout",
    "ControllerPolicy": "capri_gym.env",
    "Scenario": "capri_gym.scenario",
}

__all__ = ["__version__", "get_controller", "rollout", "rollout_batch", "ControllerPolicy", "Scenario"]


class _Face(types.ModuleType):
    """The package module: ``capri_gym.rollout`` stays the function once the submodule of the
    same name is imported (the import system binds submodules as attributes of their package;
    the module itself stays in ``sys.modules["capri_gym.rollout"]``)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "rollout" and isinstance(value, types.ModuleType):
            value = value.rollout
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Face


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'capri_gym' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
