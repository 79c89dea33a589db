"""The controller protocol shared by every registered controller, and :func:`get_controller`.

A :class:`Controller` is configuration only: which law (``name`` -> compiled ``cid``, from
the registry :mod:`capri_gym.controllers.registry`), the
controller's belief about the plant, and the convention choices of capri-model.md sections 5
and 8 (the [CHOICE]s). The law itself is compiled (:mod:`capri_gym.controllers.laws`) and
runs inside the simulation core for every lane; calling the object runs the very same
compiled function from Python, ``controller(t, measurement, reference) -> torque``.

Gains live outside the object (a gain vector per lane in the batched core). They are given in
*table units* (the paper's Tables 3-8) and resolved by :meth:`Controller.gains`; a controller
can carry one bound vector (:meth:`Controller.bind`) for the Python policy.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.controllers import laws
from capri_gym.controllers.dispatch import signals_kernel
from capri_gym.controllers.registry import SPECIFIC_OPTIONS, controller_entry, controller_names
from capri_gym.controllers.spec import GainSpec
from capri_gym.model.dynamics import plant_array
from capri_gym.model.params import PlantParams
from capri_gym.trajectories import paper_trajectory

__all__ = ["Controller", "CONTROLLER_NAMES", "GainsLike", "get_controller", "option_users"]

CONTROLLER_NAMES: tuple[str, ...] = ("pd", "sli", "spb", "c1", "c2", "c3", "c4")
"""The seven paper controllers (:func:`capri_gym.controllers.controller_names`: every
registered one)."""

OPTIONS = ("belief", "gain_scale", *SPECIFIC_OPTIONS)
"""Configuration options of a :class:`Controller`."""


def option_users() -> dict[str, tuple[str, ...]]:
    """Each option and the registered controllers it applies to."""
    names = controller_names()
    out = {"belief": names, "gain_scale": names}
    for option in SPECIFIC_OPTIONS:
        out[option] = tuple(n for n in names if option in controller_entry(n).options)
    return out

_CHOICES = {
    "spb_correction": ("velocity", "position"),
    "c4_base": ("p12d", "p12"),
    "rigid_joint2": ("d22+J22", "d22"),
}

GainsLike = str | os.PathLike | Mapping[str, Any] | np.ndarray | list | tuple
"""``"paper"``, ``"paper:N"``, a JSON gains file, ``{name: value}``, or a (G,) vector."""


@dataclass(frozen=True)
class Controller:
    """A registered controller (one of the paper's seven, or another one), configured.

    Attributes
    ----------
    name
        ``pd``, ``sli``, ``spb``, ``c1``, ``c2``, ``c3``, ``c4`` or another registered name.
    belief
        The plant the controller believes in (its model-based terms use it); the nominal
        plant by default. The simulated plant may differ.
    gain_scale
        Table units -> link-side SI for torque-type gains (section 5 [CHOICE]: 0.25, the
        gains read as motor-side N cm with the 1:25 reduction; alternatives 1, 0.5).
    kc
        C2 only: the stiffness factor of its law (N m/rad, controller units). ``None`` =
        k / gain_scale (200 by default, section 5 [CHOICE]); the alternative is k = 50.
    spb_correction
        SPB only: ``"velocity"`` kp (p12' - p22') (default, section 8.3 [CHOICE]) or
        ``"position"`` kp (p12 - p22) as printed.
    c4_base
        C4 only: base of p22d, ``"p12d"`` (default, section 8.4 [CHOICE]) or ``"p12"``.
    rigid_joint2
        SLI and SPB: joint-2 inertia of their rigid model, ``"d22+J22"`` (default, section
        8.2 [CHOICE]) or ``"d22"``.
    bound
        Gains (table units) used when the object is called without ``gains``; ``None`` =
        the paper's trajectory-1 gains. Set with :meth:`bind`.
    """

    name: str
    belief: PlantParams = field(default_factory=PlantParams.default)
    gain_scale: float = 0.25
    kc: float | None = None
    spb_correction: str = "velocity"
    c4_base: str = "p12d"
    rigid_joint2: str = "d22+J22"
    bound: tuple[float, ...] | None = None
    _o: np.ndarray = field(init=False, repr=False, compare=False)
    _Pb: np.ndarray = field(init=False, repr=False, compare=False)
    _g: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        controller_entry(self.name)  # a registered name
        if not isinstance(self.belief, PlantParams):
            raise TypeError(f"belief must be a PlantParams, got {type(self.belief).__name__}")
        _positive("gain_scale", self.gain_scale)
        if self.kc is not None:
            _positive("kc", self.kc)
        for option, allowed in _CHOICES.items():
            if getattr(self, option) not in allowed:
                raise ValueError(f"{option}={getattr(self, option)!r} is not allowed; "
                                 f"allowed: {list(allowed)}")
        defaults = {f.name: f.default for f in dataclasses.fields(Controller)}
        for option, users in option_users().items():
            if option != "belief" and self.name not in users and getattr(self, option) != defaults[option]:
                raise ValueError(f"option {option} applies to controller(s) {', '.join(users)}, "
                                 f"not {self.name}")
        g = self.spec.paper_values(1) if self.bound is None else self.spec.check(np.array(self.bound))
        object.__setattr__(self, "_o", self._options())
        object.__setattr__(self, "_Pb", plant_array(self.belief))
        object.__setattr__(self, "_g", np.ascontiguousarray(self.to_si(g)))

    # ---- identity and configuration ----------------------------------------------------------
    @property
    def cid(self) -> int:
        """Id of the compiled law (the registry's)."""
        return controller_entry(self.name).cid

    @property
    def spec(self) -> GainSpec:
        """The gain specification (names, units, bounds, paper values)."""
        return controller_entry(self.name).spec

    @property
    def kc_value(self) -> float:
        """The kc in force (N m/rad, controller units): ``kc`` or k_belief / gain_scale."""
        return self.belief.k / self.gain_scale if self.kc is None else float(self.kc)

    def _options(self) -> np.ndarray:
        o = np.zeros(laws.NO)
        o[laws.O_KC] = self.kc_value
        o[laws.O_SPB_POS] = self.spb_correction == "position"
        o[laws.O_C4_BASE_P12] = self.c4_base == "p12"
        o[laws.O_RIGID_J22] = self.rigid_joint2 == "d22+J22"
        o[laws.O_GAIN_SCALE] = self.gain_scale
        return o

    def options_array(self) -> np.ndarray:
        """(NO,) option array of the compiled law (layout ``laws.O_*``)."""
        return self._o.copy()

    def belief_array(self) -> np.ndarray:
        """(NP,) belief plant array for the compiled law."""
        return self._Pb.copy()

    def replace(self, **changes: Any) -> Controller:
        """A copy with options changed (validated like the constructor)."""
        unknown = sorted(set(changes) - set(OPTIONS) - {"bound"})
        if unknown:
            raise ValueError(f"unknown controller option(s) {unknown}; allowed: {sorted(OPTIONS)}")
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict[str, Any]:
        """The configuration as plain data (provenance records)."""
        out: dict[str, Any] = {"controller": self.name, "gain_scale": self.gain_scale,
                               "belief": self.belief.variant_name}
        for option, users in option_users().items():
            if option not in ("belief", "gain_scale") and self.name in users:
                out[option] = getattr(self, option)
        if self.name == "c2":
            out["kc"] = self.kc_value
        return out

    # ---- gains --------------------------------------------------------------------------------
    def gains(self, spec: GainsLike = "paper", traj: int | None = 1, check_bounds: bool = True) -> np.ndarray:
        """Resolve a gains specification to a validated (G,) vector in table units.

        Parameters
        ----------
        spec
            ``"paper"``: the paper's column of ``traj``; ``"paper:N"``: trajectory N's column
            on any trajectory; a path to a JSON gains file ``{"controller": name, "gains":
            {...} or [...]}`` (extra keys are provenance; a ``gain_scale`` key must match; a
            ``bounds`` key ``{name: [low, high]}``, written by ``tune`` into ``best.json``,
            replaces those gains' bounds of ``configs/controllers.yaml`` for the check);
            ``{name: value}`` with every gain; or a (G,) sequence in vector order.
        traj
            The trajectory being run (1, 2, 3; ``None`` for a user trajectory), for ``"paper"``.
        check_bounds
            Reject values outside the tuning bounds.

        Raises
        ------
        ValueError
            Unknown form, a file for another controller, wrong length, non-finite or
            out-of-bounds values (named in the message).
        """
        if isinstance(spec, str) and spec.startswith("paper"):
            return self.spec.paper_values(_paper_column(spec, traj))
        if isinstance(spec, (str, os.PathLike)):
            return self.gains(_load_gains_file(spec), traj, check_bounds)
        if isinstance(spec, Mapping):
            if "controller" in spec:
                vector = self._from_file_data(spec)
                if spec.get("bounds") is None:
                    return self.spec.check(vector, check_bounds)
                self.spec.check(vector, check_bounds=False)
                if check_bounds:
                    _check_file_bounds(self.spec, vector, spec["bounds"])
                return np.asarray(vector, dtype=float)
            return self.spec.check(self.spec.from_mapping(spec), check_bounds)
        try:
            vector = np.asarray(spec, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"cannot read gains from {spec!r}: use 'paper', 'paper:N', a JSON file, "
                             f"a dict of {list(self.spec.names)} or a vector") from None
        if vector.ndim != 1:
            raise ValueError(f"a gain vector of controller {self.name} has shape ({self.spec.size},), "
                             f"got {vector.shape}")
        return self.spec.check(vector, check_bounds)

    def _from_file_data(self, data: Mapping[str, Any]) -> np.ndarray:
        if data["controller"] != self.name:
            raise ValueError(f"the gains are for controller {data['controller']!r}, not {self.name!r}")
        if "gain_scale" in data and not math.isclose(float(data["gain_scale"]), self.gain_scale):
            raise ValueError(f"the gains were made with gain_scale={data['gain_scale']}, "
                             f"this controller uses {self.gain_scale}")
        if "gains" not in data:
            raise ValueError("a gains file needs a 'gains' entry (dict by name or list)")
        g = data["gains"]
        return self.spec.from_mapping(g) if isinstance(g, Mapping) else np.asarray(g, dtype=float)

    def to_si(self, gains: np.ndarray) -> np.ndarray:
        """Table units -> link-side SI: (G,) or (N, G) gains, torque-type ones x gain_scale."""
        g = np.asarray(gains, dtype=float)
        if g.shape[-1:] != (self.spec.size,):
            raise ValueError(f"controller {self.name} takes {self.spec.size} gains, got shape {g.shape}")
        return g * self.spec.si_factors(self.gain_scale)

    def bind(self, gains: GainsLike = "paper", traj: int | None = 1) -> Controller:
        """A copy whose calls use these gains (resolved by :meth:`gains`)."""
        return dataclasses.replace(self, bound=tuple(float(v) for v in self.gains(gains, traj)))

    # ---- the Python policy ----------------------------------------------------------------
    def __call__(self, t: float, measurement: Any, reference: Any, gains: Any = None) -> np.ndarray:
        """Link-side torques (N m) of the law at time ``t``, before any saturation.

        Parameters
        ----------
        t
            Time (s), where ``reference`` is evaluated.
        measurement
            (6,) [p11, p12, p22, p11', p12', p22'] (rad, rad/s) as the controller sees it.
        reference
            A :class:`capri_gym.trajectories.Reference` (or any callable of t giving
            (2, >=5)), or the (2, >=5) block [p11d, p12d] x orders 0..4 at ``t``.
        gains
            Gains spec for this call (:meth:`gains`); default: the bound gains.

        Returns
        -------
        numpy.ndarray
            (2,) [tau1, tau2].
        """
        out = np.empty(laws.NSIG)
        signals_kernel(self.cid)(self._gains_si(gains), self._o, self._Pb, _measurement(measurement),
                                 _reference_block(reference, t), out)
        return out[:2].copy()

    def signals(self, t: float, measurement: Any, reference: Any, gains: Any = None) -> dict[str, float]:
        """The law's internal signals (``laws.SIGNAL_NAMES``: torques, V, p22d and its two
        derivatives, s11, s12 and the controller's auxiliary error), nan where undefined."""
        out = np.empty(laws.NSIG)
        signals_kernel(self.cid)(self._gains_si(gains), self._o, self._Pb, _measurement(measurement),
                                 _reference_block(reference, t), out)
        return dict(zip(laws.SIGNAL_NAMES, out.tolist()))

    def _gains_si(self, gains: Any) -> np.ndarray:
        return self._g if gains is None else np.ascontiguousarray(self.to_si(self.gains(gains, None)))


def get_controller(name: str | Controller, **options: Any) -> Controller:
    """A controller by registry name, configured with ``options``.

    Parameters
    ----------
    name
        ``pd``, ``sli``, ``spb``, ``c1``, ``c2``, ``c3``, ``c4`` or another registered name
        (case-insensitive), or a :class:`Controller` (returned with ``options`` applied).
    **options
        ``belief`` (PlantParams), ``gain_scale`` (all); ``kc`` (c2); ``spb_correction``
        (spb); ``c4_base`` (c4); ``rigid_joint2`` (sli, spb). See :class:`Controller`.

    Raises
    ------
    ValueError
        Unknown name (the message lists the registered ones), an option that does not exist
        or does not apply to this controller, or a bad option value.
    """
    if isinstance(name, Controller):
        return name.replace(**options) if options else name
    key = name.strip().lower() if isinstance(name, str) else name
    if key not in controller_names():
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(controller_names())}")
    users = option_users()
    for option in options:
        if option not in users:
            raise ValueError(f"unknown option {option!r} for controller {key}; allowed: "
                             f"{sorted(o for o, u in users.items() if key in u)}")
        if key not in users[option]:
            raise ValueError(f"option {option} applies to controller(s) {', '.join(users[option])}, "
                             f"not {key}")
    return Controller(key, **options)


# ---- helpers ------------------------------------------------------------------------------------
def _positive(name: str, value: Any) -> None:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _paper_column(spec: str, traj: int | None) -> int:
    if spec == "paper":
        column = paper_trajectory(traj)
        if column is None:
            raise ValueError("'paper' gains are the column of trajectory 1, 2 or 3; for another "
                             "trajectory name one, e.g. 'paper:1'")
        return column
    head, _, col = spec.partition(":")
    if head != "paper" or col not in ("1", "2", "3"):
        raise ValueError(f"gains {spec!r}: expected 'paper', 'paper:1', 'paper:2' or 'paper:3'")
    return int(col)


def _check_file_bounds(spec: Any, vector: np.ndarray, box: Any) -> None:
    """Check ``vector`` against the bounds a gains file records (its search box)."""
    if not isinstance(box, Mapping):
        raise ValueError(f"gains file 'bounds' must map gain names to [low, high], got {box!r}")
    for name, value, g in zip(spec.names, np.asarray(vector, dtype=float), spec.gains):
        b = box.get(name, g.bounds)
        try:
            lo, hi = (float(v) for v in b)
        except (TypeError, ValueError):
            raise ValueError(f"gains file bounds of {name} must be [low, high], got {b!r}") from None
        if not 0 < lo < hi or not math.isfinite(hi):
            raise ValueError(f"gains file bounds of {name} must be 0 < low < high, got {b!r}")
        if not lo <= value <= hi:
            raise ValueError(f"gain {name} = {value:g} of controller {spec.controller} is outside the "
                             f"bounds [{lo:g}, {hi:g}] its file records (table units)")


def _load_gains_file(path: str | os.PathLike) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"gains {str(path)!r}: not 'paper', 'paper:N' or an existing JSON file")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"gains file {p}: not valid JSON ({exc})") from None
    except UnicodeDecodeError:
        raise ValueError(f"gains file {p}: not UTF-8 text; allowed: a JSON gains file") from None
    except OSError as exc:
        raise ValueError(f"gains file {p}: cannot be read ({exc.strerror or exc})") from None
    if not isinstance(data, dict) or "controller" not in data:
        raise ValueError(f"gains file {p}: expected an object with 'controller' and 'gains'")
    return data


def _measurement(y: Any) -> np.ndarray:
    a = np.ascontiguousarray(y, dtype=float)
    if a.shape != (6,):
        raise ValueError(f"measurement must have shape (6,), got {a.shape}")
    return a


def _reference_block(reference: Any, t: float) -> np.ndarray:
    r = reference(float(t)) if isinstance(reference, Callable) else reference
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[0] != 2 or r.shape[1] < 5:
        raise ValueError(f"reference at t must have shape (2, >=5), got {r.shape}")
    return np.ascontiguousarray(r[:, :5])
