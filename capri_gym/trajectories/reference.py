"""``make_reference``: the one entry point from a trajectory spec to a :class:`Reference`.

The built-ins are a registry ``{"1": Trajectory1, "2": Trajectory2, "3": Trajectory3}``
whose option defaults are read from ``configs/trajectories.yaml``; user trajectories come
from a file, a mapping, or any object already satisfying the protocol.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from functools import lru_cache
from numbers import Integral
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.config import check_keys, load_config
from capri_gym.trajectories.base import SAMPLE_ORDERS, Reference
from capri_gym.trajectories.builtin import Trajectory1, Trajectory2, Trajectory3
from capri_gym.trajectories.user import from_definition, wrap_callable

__all__ = ["make_reference", "builtin_defaults", "validate_reference", "paper_trajectory", "BUILTINS"]

BUILTINS: dict[str, type] = {"1": Trajectory1, "2": Trajectory2, "3": Trajectory3}
"""Registry of the paper's trajectories: spec -> frozen dataclass (options as fields)."""

_FORMS = (
    "1, 2, 3 (built-in; int or str), a path to a .yaml/.yml/.json user definition, "
    "a dict user definition (type: sines), or an object satisfying the Reference protocol "
    "or returning (2, >=5, *shape(t)) when called"
)
_USER_SUFFIXES = (".yaml", ".yml", ".json")


@lru_cache(maxsize=1)
def _defaults_file() -> dict[str, dict[str, Any]]:
    cfg = {str(key): value for key, value in load_config("trajectories").items()}
    check_keys(cfg, BUILTINS, "trajectories in configs/trajectories.yaml")
    for key, cls in BUILTINS.items():
        fields = [f.name for f in dataclasses.fields(cls)]
        check_keys(cfg.get(key) or {}, fields, f"defaults of trajectory {key}")
        missing = sorted(set(fields) - set(cfg.get(key) or {}))
        if missing:
            raise ValueError(f"configs/trajectories.yaml: trajectory {key} lacks defaults {missing}")
    return cfg


def builtin_defaults(trajectory: int | str) -> dict[str, Any]:
    """The default options of built-in trajectory 1, 2 or 3 (a fresh copy)."""
    key = _builtin_key(trajectory)
    if key is None:
        raise ValueError(f"unknown built-in trajectory {trajectory!r}; allowed: {list(BUILTINS)}")
    return dict(_defaults_file()[key])


def _builtin_key(spec: Any) -> str | None:
    if isinstance(spec, Integral) and not isinstance(spec, bool):
        return str(int(spec)) if str(int(spec)) in BUILTINS else None
    if isinstance(spec, str) and spec.strip() in BUILTINS:
        return spec.strip()
    return None


def paper_trajectory(spec: Any) -> int | None:
    """1, 2 or 3 when ``spec`` is one of the paper's trajectories, else ``None``.

    The one rule for "is this paper trajectory N?" (whose gain column ``"paper"`` means, how
    runs are labelled): the integers 1-3, the strings ``"1"``-``"3"`` (spaces ignored) and
    the built-in references :class:`Trajectory1`-:class:`Trajectory3` themselves (whatever
    their options). Everything else (user files and mappings, other references) is ``None``.
    """
    key = _builtin_key(spec)
    if key is None:
        key = next((k for k, cls in BUILTINS.items() if type(spec) is cls), None)
    return None if key is None else int(key)


def _make_builtin(key: str, options: Mapping[str, Any]) -> Reference:
    params = builtin_defaults(key)
    check_keys(options, params, f"option(s) for trajectory {key}")
    params.update(options)
    return BUILTINS[key](**params)


def _load_user_file(spec: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(spec)
    if path.suffix.lower() not in _USER_SUFFIXES or not path.is_file():
        raise ValueError(f"unknown trajectory spec {str(spec)!r} (not an existing file); allowed: {_FORMS}")
    return load_config(path)


def validate_reference(ref: Any) -> Reference:
    """Check that ``ref`` honours the :class:`Reference` contract; return it unchanged.

    Checks ``name`` (str), ``orders`` (int >= 5), the shape of ``ref(0.0)``, the layout of
    ``ref.sample`` and that ``describe()`` gives a dict. Raises ``ValueError`` otherwise.
    """
    if not isinstance(ref.name, str) or not isinstance(ref.orders, Integral) or ref.orders < SAMPLE_ORDERS:
        raise ValueError(
            f"reference {ref!r}: needs name (str) and orders (int >= {SAMPLE_ORDERS}), "
            f"got name={ref.name!r}, orders={ref.orders!r}"
        )
    shape = np.shape(ref(0.0))
    if shape != (2, ref.orders):
        raise ValueError(f"reference {ref.name!r}: ref(0.0) has shape {shape}, expected {(2, ref.orders)}")
    samples = ref.sample(2e-3, 1e-3)
    ok = samples.shape == (3, 2, SAMPLE_ORDERS) and samples.dtype == np.float64
    if not ok or not samples.flags.c_contiguous:
        raise ValueError(f"reference {ref.name!r}: sample(2e-3, 1e-3) must be C-contiguous float64 (3, 2, 5)")
    if not isinstance(ref.describe(), dict):
        raise ValueError(f"reference {ref.name!r}: describe() must return a dict")
    return ref


def make_reference(spec: Any, **options: Any) -> Reference:
    """Build the reference trajectory named by ``spec``.

    Parameters
    ----------
    spec
        ``1``, ``2``, ``3`` (int or str): the paper's trajectories (capri-model.md section 7);
        a path to a YAML/JSON user definition or the same definition as a dict (format in
        :mod:`capri_gym.trajectories.user`); an object satisfying :class:`Reference`
        (validated, returned as is); or a callable returning ``(2, >=5, *np.shape(t))``
        (wrapped).
    **options
        Built-ins only; they override the defaults of ``configs/trajectories.yaml``.
        Trajectories 1, 2: ``phase`` ("literal" | "integral"), ``a`` (1/s), ``omega``
        (rad/s), ``amplitude`` (rad; p12d of traj 1, p11d of traj 2), ``amplitude2`` (rad;
        traj 2's p12d). Trajectory 3: ``square`` ("symmetric" | "offset"), ``n`` (filter
        order >= 1), ``b`` (1/s), ``period`` (s), ``amplitude`` (rad).

    Returns
    -------
    Reference

    Raises
    ------
    ValueError
        Unknown spec (the message lists the allowed forms), unknown option names or bad
        option values (the message names the value and what is allowed).
    """
    key = _builtin_key(spec)
    if key is not None:
        return _make_builtin(key, options)
    if options:
        raise ValueError(f"options {sorted(options)} apply to the built-in trajectories 1, 2, 3 only")
    if isinstance(spec, Mapping):
        return from_definition(spec)
    if isinstance(spec, (str, os.PathLike)):
        return from_definition(_load_user_file(spec))
    if isinstance(spec, Reference):
        return validate_reference(spec)
    if callable(spec):
        return wrap_callable(spec)
    raise ValueError(f"unknown trajectory spec {spec!r}; allowed: {_FORMS}")
