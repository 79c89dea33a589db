"""Trajectory families: seeded random references within the rig's envelope.

A family draws references to train on (a tuner's training set, an RL agent's reference per
reset) without ever showing the paper's trajectories 1-3::

    from capri_gym.trajectories.families import make_family

    family = make_family("sines")            # options of configs/families.yaml, overridable
    refs = family.sample(0, 4)               # 4 references, the same for seed 0 every time
    refs = family.sample(rng, 1)             # from a numpy Generator (e.g. one per env reset)
    again = family.member(seed, index)       # member ``index`` of ``sample(seed, n)``, n > index

Member ``i`` of ``sample(seed, n)`` is drawn from its own stream ``default_rng([seed, i])``, so
``sample(seed, 3)`` is the start of ``sample(seed, 5)`` and a tuner that uses the same seed
for every trial gives every trial the same members (common random numbers). A Generator
draws one member seed per reference from it. Every reference is a :class:`Reference`
(``ref(t)``, ``ref.sample(T, Ts)``, ``ref.describe()``) with exact derivatives 0..5 and
starts at rest at 0 rad, as trajectories 1 and 3 do.

Families (bounds and options in ``configs/families.yaml``):

``sines``
    Per joint, ``w(t) sum_i A_i sin(omega_i t + phase_i)`` with the window
    ``w = (1 - e^{-ramp t})^4`` (0 before t = 0), 1-3 terms, uniform frequencies, and
    amplitudes scaled so that ``sum |A_i| <= amplitude``, ``sum |A_i| omega_i <= max_velocity``
    and ``sum |A_i| omega_i^2 <= max_acceleration``: the envelope of trajectories 1-3.
``steps``
    Per joint, piecewise-constant random levels (random dwell times) through the filter
    ``(b/(s+b))^n`` at rest at t = 0, like trajectory 3 (``coupled``: p11d = -p12d).

Feasibility: a draw is kept only when the exact inverse-dynamics torque of the nominal plant
(:func:`capri_gym.feasibility.feasibility`, what ``capri info --traj`` reports) stays within
``torque_margin x saturation`` over ``duration``; otherwise it is redrawn (``max_tries``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral
from typing import Any, ClassVar

import numpy as np

from capri_gym.config import check_keys, load_config
from capri_gym.feasibility import feasibility
from capri_gym.model import PlantParams
from capri_gym.trajectories.base import ClosedFormReference, Reference
from capri_gym.trajectories.builtin import erlang_step_derivatives, ramp_derivatives

__all__ = ["FAMILIES", "make_family", "family_defaults", "SinesFamily", "StepsFamily",
           "WindowedSines", "FilteredSteps", "parse_family_spec"]

SeedLike = int | np.random.Generator


# ---- the references --------------------------------------------------------------------
@dataclass(frozen=True)
class WindowedSines(ClosedFormReference):
    """[p11d, p12d] = w(t) sum_i A_i sin(omega_i t + phase_i), w = (1 - e^{-ramp t})^4.

    Parameters
    ----------
    terms
        Per joint (p11d, p12d) a tuple of (amplitude rad, omega rad/s, phase rad).
    ramp
        Window rate (1/s), > 0. Before t = 0 every order is 0.
    name
        Identifier (``sines-s<seed>-m<index>`` for family members).
    origin
        Family, seed, index and options of the family that drew it (provenance).
    """

    terms: tuple[tuple[tuple[float, float, float], ...], tuple[tuple[float, float, float], ...]]
    ramp: float
    name: str = "windowed_sines"
    origin: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)

    def describe(self) -> dict[str, Any]:
        """The definition and the family origin (``make_family(...).member`` rebuilds it)."""
        return {"type": "windowed_sines", "name": self.name, "ramp": self.ramp,
                "p11d": [list(t) for t in self.terms[0]], "p12d": [list(t) for t in self.terms[1]],
                "origin": dict(self.origin)}

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        orders = self.orders
        tc = np.maximum(t, 0.0)
        window = ramp_derivatives(tc, self.ramp, 1.0, orders) * (t >= 0.0)
        m = np.arange(orders).reshape(orders, 1)
        out = np.zeros((2, orders) + t.shape)
        for joint, terms in enumerate(self.terms):
            sines = np.zeros((orders,) + t.shape)
            for amplitude, omega, phase in terms:
                sines += amplitude * omega**m * np.sin(omega * t + phase + m * (0.5 * math.pi))
            for order in range(orders):  # Leibniz: (w s)^(m) = sum_k C(m, k) w^(k) s^(m-k)
                out[joint, order] = sum(math.comb(order, k) * window[k] * sines[order - k]
                                        for k in range(order + 1))
        return out


@dataclass(frozen=True)
class FilteredSteps(ClosedFormReference):
    """[p11d, p12d] = (b/(s+b))^n applied to piecewise-constant levels, at rest at t = 0.

    Parameters
    ----------
    switches
        Switching instants (s), increasing, the first at 0.
    levels
        Per joint the level held from each switch on (rad); same length as ``switches``.
    n, b
        Filter order (>= 1) and pole (1/s).
    name, origin
        As :class:`WindowedSines`.
    """

    switches: tuple[float, ...]
    levels: tuple[tuple[float, ...], tuple[float, ...]]
    n: int
    b: float
    name: str = "filtered_steps"
    origin: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False)

    def describe(self) -> dict[str, Any]:
        """The definition and the family origin."""
        return {"type": "filtered_steps", "name": self.name, "n": self.n, "b": self.b,
                "switches": list(self.switches), "p11d": list(self.levels[0]),
                "p12d": list(self.levels[1]), "origin": dict(self.origin)}

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros((2, self.orders) + t.shape)
        for joint, levels in enumerate(self.levels):
            previous = 0.0
            for t_j, level in zip(self.switches, levels):
                out[joint] += (level - previous) * erlang_step_derivatives(t - t_j, self.n, self.b,
                                                                           self.orders)
                previous = level
        return out


# ---- the families ----------------------------------------------------------------------
def _pair(value: Any, name: str, integer: bool = False) -> tuple[float, float]:
    ok = isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
    kind = Integral if integer else (int, float)
    if ok and all(isinstance(v, kind) and not isinstance(v, bool) for v in value) and value[0] <= value[1]:
        return (int(value[0]), int(value[1])) if integer else (float(value[0]), float(value[1]))
    what = "integers" if integer else "numbers"
    raise ValueError(f"{name}={value!r} is not allowed: must be [low, high], two {what} with low <= high")


def _positive(value: Any, name: str, unit: str) -> float:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
        return float(value)
    raise ValueError(f"{name}={value!r} is not allowed: must be a finite number > 0 ({unit})")


@dataclass(frozen=True, kw_only=True)
class _Family:
    """What both families share: the feasibility gate and the seeding."""

    duration: float
    torque_margin: float
    saturation: tuple[float, float]
    variant: str
    check_Ts: float
    max_tries: int
    name: ClassVar[str] = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _positive(self.duration, "duration", "s"))
        object.__setattr__(self, "check_Ts", _positive(self.check_Ts, "check_Ts", "s"))
        margin = _positive(self.torque_margin, "torque_margin", "-")
        if margin > 1:
            raise ValueError(f"torque_margin={margin!r} is not allowed: must be in (0, 1]")
        object.__setattr__(self, "torque_margin", margin)
        sat = _pair(self.saturation, "saturation")
        object.__setattr__(self, "saturation", tuple(_positive(v, "saturation", "N m") for v in sat))
        if not isinstance(self.max_tries, Integral) or isinstance(self.max_tries, bool) or self.max_tries < 1:
            raise ValueError(f"max_tries={self.max_tries!r} is not allowed: must be an integer >= 1")
        self.plant  # noqa: B018 - validates the variant name

    @property
    def plant(self) -> PlantParams:
        """The nominal plant of the feasibility check."""
        return PlantParams.variant(self.variant)

    def options(self) -> dict[str, Any]:
        """The family's options (``make_family(name, **options)`` rebuilds it)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    def feasible(self, ref: Reference) -> bool:
        """Feed-forward torque within ``torque_margin x saturation`` over ``duration``."""
        limit = tuple(self.torque_margin * s for s in self.saturation)
        return feasibility(self.plant, ref, T=self.duration, Ts=self.check_Ts, saturation=limit).feasible

    def member(self, seed: int, index: int = 0) -> Reference:
        """Member ``index`` of ``sample(seed, n)``: the first feasible draw of stream [seed, index].

        Raises
        ------
        ValueError
            A negative seed or index, or no feasible draw in ``max_tries``.
        """
        for value, what in ((seed, "seed"), (index, "index")):
            if not isinstance(value, Integral) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{what}={value!r} is not allowed: must be an integer >= 0")
        rng = np.random.default_rng([int(seed), int(index)])
        origin = {"family": self.name, "seed": int(seed), "index": int(index), "options": self.options()}
        name = f"{self.name}-s{int(seed)}-m{int(index)}"
        for _ in range(self.max_tries):
            ref = self._draw(rng, name, origin)
            if self.feasible(ref):
                return ref
        raise ValueError(f"family {self.name!r}: no feasible member for seed {seed}, index {index} in "
                         f"{self.max_tries} draws; allowed: wider torque_margin, smaller amplitudes")

    def sample(self, seed: SeedLike, n: int) -> list[Reference]:
        """``n`` feasible references.

        Parameters
        ----------
        seed
            An int >= 0: members 0..n-1 of that seed (reproducible, prefix-stable); or a
            ``numpy.random.Generator``: each member's seed is drawn from it.
        n
            Number of references, >= 0.
        """
        if not isinstance(n, Integral) or isinstance(n, bool) or n < 0:
            raise ValueError(f"n={n!r} is not allowed: must be an integer >= 0")
        if isinstance(seed, np.random.Generator):
            return [self.member(int(seed.integers(2**32)), 0) for _ in range(n)]
        return [self.member(seed, i) for i in range(n)]

    def _draw(self, rng: np.random.Generator, name: str, origin: dict[str, Any]) -> Reference:
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class SinesFamily(_Family):
    """Windowed sums of sines (:class:`WindowedSines`) within the paper's envelope.

    Parameters
    ----------
    terms
        [low, high] number of terms per joint.
    omega
        [low, high] term frequency (rad/s), uniform.
    amplitude
        [low, high] of sum |A_i| per joint (rad).
    max_velocity, max_acceleration
        Bounds on sum |A_i| omega_i (rad/s) and sum |A_i| omega_i^2 (rad/s^2) per joint.
    ramp
        Window rate (1/s).
    duration, torque_margin, saturation, variant, check_Ts, max_tries
        The feasibility gate (see the module docstring).
    """

    terms: tuple[int, int]
    omega: tuple[float, float]
    amplitude: tuple[float, float]
    max_velocity: float
    max_acceleration: float
    ramp: float
    name: ClassVar[str] = "sines"

    def __post_init__(self) -> None:
        super().__post_init__()
        terms = _pair(self.terms, "terms", integer=True)
        if terms[0] < 1:
            raise ValueError(f"terms={list(terms)} is not allowed: must be at least 1 per joint")
        object.__setattr__(self, "terms", terms)
        omega = _pair(self.omega, "omega")
        _positive(omega[0], "omega", "rad/s")
        object.__setattr__(self, "omega", omega)
        amplitude = _pair(self.amplitude, "amplitude")
        _positive(amplitude[0], "amplitude", "rad")
        object.__setattr__(self, "amplitude", amplitude)
        for key, unit in (("max_velocity", "rad/s"), ("max_acceleration", "rad/s^2"), ("ramp", "1/s")):
            object.__setattr__(self, key, _positive(getattr(self, key), key, unit))

    def _joint(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], ...]:
        k = int(rng.integers(self.terms[0], self.terms[1] + 1))
        omega = rng.uniform(self.omega[0], self.omega[1], k)
        weight = rng.uniform(0.2, 1.0, k) * rng.choice((-1.0, 1.0), k)
        phase = rng.uniform(0.0, 2.0 * math.pi, k)
        total = rng.uniform(*self.amplitude)
        amp = total * weight / np.abs(weight).sum()
        scale = min(1.0, self.max_velocity / float(np.abs(amp) @ omega),
                    self.max_acceleration / float(np.abs(amp) @ omega**2))
        return tuple((float(a * scale), float(w), float(p)) for a, w, p in zip(amp, omega, phase))

    def _draw(self, rng: np.random.Generator, name: str, origin: dict[str, Any]) -> Reference:
        return WindowedSines(terms=(self._joint(rng), self._joint(rng)), ramp=self.ramp, name=name,
                             origin=origin)


@dataclass(frozen=True, kw_only=True)
class StepsFamily(_Family):
    """Filtered random steps (:class:`FilteredSteps`), like trajectory 3.

    Parameters
    ----------
    levels
        [low, high] of each level (rad), uniform.
    dwell
        [low, high] time between switches (s), uniform.
    coupled
        ``True``: p11d = -p12d (trajectory 3's shape); ``False``: independent levels.
    n, b
        Filter order (>= 1) and pole (1/s).
    duration, torque_margin, saturation, variant, check_Ts, max_tries
        The feasibility gate (see the module docstring); switches are drawn up to ``duration``.
    """

    levels: tuple[float, float]
    dwell: tuple[float, float]
    coupled: bool
    n: int
    b: float
    name: ClassVar[str] = "steps"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "levels", _pair(self.levels, "levels"))
        dwell = _pair(self.dwell, "dwell")
        _positive(dwell[0], "dwell", "s")
        object.__setattr__(self, "dwell", dwell)
        if not isinstance(self.coupled, bool):
            raise ValueError(f"coupled={self.coupled!r} is not allowed: must be true or false")
        if not isinstance(self.n, Integral) or isinstance(self.n, bool) or self.n < 1:
            raise ValueError(f"n={self.n!r} is not allowed: must be an integer >= 1")
        object.__setattr__(self, "b", _positive(self.b, "b", "1/s"))

    def _draw(self, rng: np.random.Generator, name: str, origin: dict[str, Any]) -> Reference:
        switches = [0.0]
        while (nxt := switches[-1] + float(rng.uniform(*self.dwell))) < self.duration:
            switches.append(nxt)
        p12 = tuple(float(v) for v in rng.uniform(*self.levels, len(switches)))
        p11 = tuple(-v for v in p12) if self.coupled else tuple(
            float(v) for v in rng.uniform(*self.levels, len(switches)))
        return FilteredSteps(switches=tuple(switches), levels=(p11, p12), n=int(self.n), b=self.b,
                             name=name, origin=origin)


FAMILIES: dict[str, type[_Family]] = {"sines": SinesFamily, "steps": StepsFamily}
"""Registry: family name -> class; defaults in ``configs/families.yaml``."""


@lru_cache(maxsize=1)
def _defaults_file() -> dict[str, dict[str, Any]]:
    cfg = load_config("families")
    check_keys(cfg, FAMILIES, "families in configs/families.yaml")
    for name, cls in FAMILIES.items():
        fields = [f.name for f in dataclasses.fields(cls)]
        check_keys(cfg.get(name) or {}, fields, f"options of family {name!r}")
        missing = sorted(set(fields) - set(cfg.get(name) or {}))
        if missing:
            raise ValueError(f"configs/families.yaml: family {name!r} lacks options {missing}")
    return cfg


def family_defaults(name: str) -> dict[str, Any]:
    """The default options of family ``name`` (a fresh copy of ``configs/families.yaml``)."""
    if name not in FAMILIES:
        raise ValueError(f"unknown trajectory family {name!r}; allowed: {sorted(FAMILIES)}")
    return dict(_defaults_file()[name])


def make_family(name: str, **options: Any) -> SinesFamily | StepsFamily:
    """The family ``name`` (``"sines"`` or ``"steps"``) with ``options`` over its defaults.

    Raises
    ------
    ValueError
        Unknown family or option names (listing the allowed ones), or bad option values.
    """
    params = family_defaults(name)
    check_keys(options, params, f"option(s) of family {name!r}")
    params.update(options)
    return FAMILIES[name](**params)


def parse_family_spec(text: Any) -> str | None:
    """``"family:sines"`` -> ``"sines"``; anything that is not a ``family:`` spec -> ``None``.

    Raises
    ------
    ValueError
        ``family:<name>`` with an unknown name.
    """
    if not isinstance(text, str) or not text.strip().startswith("family:"):
        return None
    name = text.strip()[len("family:"):]
    if name not in FAMILIES:
        raise ValueError(f"unknown trajectory family {text!r}; allowed: "
                         f"{', '.join('family:' + k for k in sorted(FAMILIES))}")
    return name
