"""Closed-loop polynomials and poles of a law's single-link loops, for given gains.

Each registered controller with a pole structure (:class:`capri_gym.controllers.structure.
PoleStructure`) has two loops, ``joint1`` and ``joint2``; their factors are expressions in
the gains (link-side SI) and the plant's single-link numbers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from capri_gym.controllers import CONTROLLER_NAMES, controller_entry, controller_names, gain_spec
from capri_gym.controllers.structure import LOOPS, Factors, Loop, PoleStructure, SingleLink
from capri_gym.model import PlantParams

__all__ = ["CONTROLLERS", "LOOPS", "SingleLink", "closed_loop_polynomials", "closed_loop_poles",
           "structure_of", "gain_tables", "to_si", "to_table_units", "numeric_w", "poly", "roots",
           "match", "residual", "is_real", "positive"]

CONTROLLERS = CONTROLLER_NAMES
"""The paper's seven controllers (every registered one is accepted)."""


def structure_of(controller: str) -> PoleStructure:
    """The registered pole structure of ``controller``.

    Raises
    ------
    ValueError
        Unknown controller, or one registered without a structure.
    """
    if controller not in controller_names():
        raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(controller_names())}")
    poles = controller_entry(controller).poles
    if poles is None:
        with_structure = [n for n in controller_names() if controller_entry(n).poles is not None]
        raise ValueError(f"controller {controller!r} has no pole structure; allowed: "
                         f"{', '.join(with_structure)}")
    return poles


def gain_tables(controller: str) -> tuple[dict[str, bool], dict[str, tuple[float, float]], dict[str, float]]:
    """Torque flags, bounds and trajectory-1 paper values (table units) of the gain specification."""
    spec = gain_spec(controller)
    torque = {g.name: g.torque for g in spec.gains}
    bounds = {g.name: g.bounds for g in spec.gains}
    return torque, bounds, spec.as_dict(spec.paper_values(1))


def positive(name: str, value: Any) -> float:
    """``value`` as a float, if a finite number > 0 (else ValueError naming ``name``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def is_real(coeffs: np.ndarray) -> bool:
    """Whether a (possibly complex) coefficient vector is real up to rounding."""
    return bool(np.abs(np.imag(coeffs)).max() <= 1e-9 * max(1.0, np.abs(coeffs).max()))


def to_si(gains: Mapping[str, float], torque: Mapping[str, bool], gain_scale: float) -> dict[str, float]:
    """Table units -> link-side SI."""
    return {n: float(v) * (gain_scale if torque[n] else 1.0) for n, v in gains.items()}


def to_table_units(gains_si: Mapping[str, float], torque: Mapping[str, bool], gain_scale: float) -> dict:
    """Link-side SI -> table units."""
    return {n: float(v) / (gain_scale if torque[n] else 1.0) for n, v in gains_si.items()}


def numeric_w(loop: Loop, g: Mapping[str, float]) -> float | None:
    return None if loop.product is None else g[loop.product[0]] * g[loop.product[1]]


def poly(factors: Factors) -> np.ndarray:
    out = np.ones(1)
    for lead, lower in factors:
        out = np.polynomial.polynomial.polymul(out, [*(float(c) for c in lower), lead])
    return out


def closed_loop_polynomials(controller: str, gains: Mapping[str, float], plant: PlantParams | None = None,
                            gain_scale: float = 0.25) -> dict[str, np.ndarray]:
    """Closed-loop characteristic polynomials of the single-link loops.

    Parameters
    ----------
    controller
        A registered controller with a pole structure (the paper's seven).
    gains
        All gains of the controller by name, paper units (the gain specification's names).
    plant
        Plant parameters (default :meth:`PlantParams.default`).
    gain_scale
        Table units -> link-side SI factor of the torque-type gains.

    Returns
    -------
    dict
        ``{"joint1": c, "joint2": c}``, coefficients ascending in s (not monic).
    """
    loops = structure_of(controller).loops
    torque = gain_tables(controller)[0]
    gain_spec(controller).from_mapping(gains)  # every gain, no other
    g = to_si(gains, torque, positive("gain_scale", gain_scale))
    p = SingleLink.from_plant(plant or PlantParams.default(), gain_scale)
    return {name: poly(loop.factors(g, numeric_w(loop, g), p))
            for name, loop in zip(LOOPS, loops)}


def closed_loop_poles(controller: str, gains: Mapping[str, float], plant: PlantParams | None = None,
                      gain_scale: float = 0.25) -> dict[str, tuple[complex, ...]]:
    """Closed-loop poles (1/s) of the single-link loops; arguments as :func:`closed_loop_polynomials`."""
    polys = closed_loop_polynomials(controller, gains, plant, gain_scale)
    return {name: tuple(complex(r) for r in roots(c)) for name, c in polys.items()}


def roots(poly: np.ndarray) -> np.ndarray:
    """Roots of an ascending coefficient vector, as complex."""
    return np.polynomial.polynomial.polyroots(poly).astype(complex)


def match(achieved: Sequence[complex], target: Sequence[complex]) -> tuple[tuple[complex, ...], tuple]:
    """Achieved poles reordered to the targets minimising the worst relative error."""
    best = None
    for perm in itertools.permutations(achieved):
        err = tuple(abs(a - t) / abs(t) for a, t in zip(perm, target))
        if best is None or max(err) < max(best[1]):
            best = (tuple(perm), err)
    return best


def residual(poly: np.ndarray, target: Sequence[complex]) -> float:
    t = np.real(np.poly(target))[::-1][:-1]
    return float(np.linalg.norm(poly[:-1] / poly[-1] / t - 1.0))
