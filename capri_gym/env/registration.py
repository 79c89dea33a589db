"""Registration of the env variants with Gymnasium, without importing gymnasium early.

The variants are :data:`capri_gym.env.variants.VARIANTS` (``capri_gym/CapriArm-Ideal-v0``,
..., ``capri_gym/CapriArm-v0``).

``import capri_gym`` must not load gymnasium (``import capri_gym.model`` stays light), yet
``gymnasium.make("capri_gym/CapriArm-v0")`` must work after ``import capri_gym`` whichever of
the two was imported first. :func:`register_when_gymnasium_is_imported` registers now when
gymnasium is loaded, else once its import finishes (a one-shot finder on ``sys.meta_path``).
The entry points are strings, so registering loads none of the env's modules.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType

from capri_gym.env.variants import register_variants

__all__ = ["ENV_ID", "register_envs", "register_when_gymnasium_is_imported"]

ENV_ID = "capri_gym/CapriArm-v0"


def register_envs() -> None:
    """Register the variants of :mod:`capri_gym.env.variants` with Gymnasium (idempotent)."""
    register_variants()


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds gymnasium through the other finders and registers the env once it has loaded."""

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; also keeps the lookup below from recursing
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module: ModuleType) -> None:
            exec_module(module)
            register_envs()

        spec.loader.exec_module = exec_then_register
        return spec


def register_when_gymnasium_is_imported() -> None:
    """:func:`register_envs` now if gymnasium is loaded, else right after its import."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())
