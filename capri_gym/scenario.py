"""``Scenario``: one closed-loop experiment of the Capri arm, apart from the gains and seeds.

A Scenario is a frozen, validated value: the true plant, the controller's belief of it, the
artefact profile (its ``saturation`` is the one current limit of a run), the sampling and
integration settings, the trajectory, the initial state and the metric window. Every
consumer (the env, ``rollout``/``rollout_batch``, the tuner's evaluator, ``reproduce``,
``capri bench``, the period profile) takes one, and only :meth:`Scenario.lane_inputs` turns it
into the arrays of the compiled core.

API summary
-----------
``Scenario(plant=..., belief=None, artefacts="paper", sim=SimConfig(), trajectory=1,
x0=None, window=None)``
    Loose forms are accepted and normalised: a plant variant name, an artefact profile
    name / file / mapping, ``x0="offset"``; ``belief=None`` believes ``plant``;
    ``window=None`` is :func:`metric_window` of the episode length ``sim.T``.
``Scenario.from_overrides({"plant.k": 20, ...}, base=None)``, ``s.replace(**{...})``
    A copy with fields changed by dotted name (:meth:`Scenario.fields` lists them):
    ``plant``, ``plant.<param>``, ``belief``, ``belief.<param>``, ``artefacts``,
    ``artefacts.<stage>``, ``artefacts.<stage>.<param>``, ``artefacts.saturation``,
    ``artefacts.current_unit_a``, ``artefacts.delay_s``, ``sim``, ``sim.<Ts|substeps|T|
    max_angle|max_speed>``, ``trajectory``, ``x0``, ``window``. A bad name or value raises
    a one-line ``ValueError`` naming the field (and the allowed names).
``s.resolved()``
    Substeps fixed for the artefacts, belief and window explicit.
``s.reference``, ``s.samples``
    The trajectory (built once) and its (n+1, 2, 5) samples at the control period (cached).
``s.paper_trajectory``
    1, 2, 3 when the trajectory is one of the paper's, else ``None`` (the one rule,
    :func:`capri_gym.trajectories.paper_trajectory`).
``s.lane_inputs(controller, gains, seeds)``
    Every array the compiled core needs (:class:`LaneInputs`; ``.run()`` runs them).
``s.plant_arrays(seeds)``, ``s.artefact_array()``, ``s.current_limits``, ``s.metrics(...)``
    The pieces, for consumers that step lanes themselves (the env).
``s.describe()``
    Plain data for provenance.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig, get_profile
from capri_gym.artefacts.profiles import STAGES
from capri_gym.controllers import Controller, get_controller
from capri_gym.metrics import compute_metrics
from capri_gym.model.params import PlantParams
from capri_gym.sim import BatchResult, SimConfig
from capri_gym.sim.cores import run_lanes
from capri_gym.trajectories import Reference, make_reference, paper_trajectory

__all__ = ["Scenario", "LaneInputs", "metric_window", "OFFSET_X0"]

OFFSET_X0 = (0.0, 0.4, 0.4, 0.0, 0.0, 0.0)
"""The paper's nonzero initial condition p12(0) = p22(0) = 0.4 rad (section 6 [CHOICE])."""

_TOP = ("plant", "belief", "artefacts", "sim", "trajectory", "x0", "window")
_PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams) if f.name != "variant_name")
_SIM_FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig))
_ARTEFACT_SCALARS = ("saturation", "current_unit_a", "delay_s")


def metric_window(T: float) -> tuple[float, float]:
    """The error window: 10-20 s (section 10), or (T/2, T) for runs shorter than 20 s."""
    return (10.0, 20.0) if T >= 20.0 else (0.5 * T, T)


@dataclass(frozen=True, eq=False)
class LaneInputs:
    """The arrays of N lanes of the compiled core (:func:`capri_gym.sim.run_batch`).

    Attributes
    ----------
    controller
        The controller, configured with the scenario's belief.
    gains, gains_si
        (N, G) gains in table units and in link-side SI.
    options
        (NO,) controller options.
    plants
        (N, NP) true plant of each lane (mismatch of its seed, friction).
    beliefs
        (NP,) the controller's belief.
    artefacts
        (NA,) artefact array.
    ref
        (n+1, 2, 5) reference samples (shared: do not modify).
    x0
        (6,) or (N, 6) initial states (rad, rad/s).
    seeds
        (N,) run seeds.
    sim
        The resolved sampling settings.
    """

    controller: Controller
    gains: np.ndarray
    gains_si: np.ndarray
    options: np.ndarray
    plants: np.ndarray
    beliefs: np.ndarray
    artefacts: np.ndarray
    ref: np.ndarray
    x0: np.ndarray
    seeds: np.ndarray
    sim: SimConfig

    def lanes(self, lo: int, hi: int) -> LaneInputs:
        """Lanes lo .. hi-1 alone (the shared arrays are not copied)."""
        x0 = self.x0 if self.x0.ndim == 1 else self.x0[lo:hi]
        return dataclasses.replace(self, gains=self.gains[lo:hi], gains_si=self.gains_si[lo:hi],
                                   plants=self.plants[lo:hi], x0=x0, seeds=self.seeds[lo:hi])

    def run(self, record_full: bool = False, core: str = "scalar", noise: str = "pcg64") -> BatchResult:
        """Run the lanes in one call of the compiled core.

        Parameters
        ----------
        record_full
            Also keep the full trace (states, measurements, torques, V).
        core
            ``"scalar"`` (the default of every command), ``"exact"`` (the lane-vector core,
            bit-identical to it) or ``"fast"`` (the lane-vector core with the vector trig,
            within 1 ulp per sin/cos): :func:`capri_gym.sim.cores.run_lanes`.
        noise
            ``"pcg64"`` (default: each seed's PCG64 streams, capri-artefacts.md section 4) or
            ``"philox"`` (counter-based, :mod:`capri_gym.artefacts.philox`; every core).
        """
        return run_lanes(self.controller.cid, self.gains_si, self.options, self.plants, self.beliefs,
                         self.artefacts, self.ref, self.x0, self.seeds, self.sim, record_full,
                         core=core, noise=noise)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment apart from the gains and seeds (see the module docstring).

    Attributes
    ----------
    plant
        Nominal true plant (before the profile's mismatch), default ``chain25``.
    belief
        The plant the controller believes in; ``None`` = ``plant``.
    artefacts
        Sensor and actuator artefacts; ``artefacts.saturation`` is the torque limit (N m).
    sim
        Control period ``Ts`` (s), RK4 ``substeps`` (``None`` = auto for the artefacts),
        episode length ``T`` (s) and divergence bounds.
    trajectory
        Trajectory spec of :func:`capri_gym.trajectories.make_reference` (1, 2, 3, a user
        file or mapping, a Reference).
    x0
        Initial state [p11, p12, p22, p11', p12', p22'] (rad, rad/s).
    window
        Metric window (s); ``None`` = :func:`metric_window` of ``sim.T``.
    """

    plant: PlantParams = field(default_factory=PlantParams.default)
    belief: PlantParams | None = None
    artefacts: ArtefactConfig = field(default_factory=lambda: get_profile("paper"))
    sim: SimConfig = SimConfig()
    trajectory: Any = 1
    x0: tuple[float, ...] = (0.0,) * 6
    window: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "plant", _plant(self.plant, "plant"))
        if self.belief is not None:
            set_(self, "belief", _plant(self.belief, "belief"))
        if not isinstance(self.artefacts, ArtefactConfig):
            set_(self, "artefacts", _field_error("artefacts", get_profile, self.artefacts))
        if not isinstance(self.sim, SimConfig):
            raise ValueError(f"Scenario.sim must be a SimConfig, got {self.sim!r}")
        set_(self, "x0", _x0(self.x0))
        if self.window is not None:
            set_(self, "window", _window(self.window, self.sim.T))
        self.__dict__["reference"] = _field_error("trajectory", make_reference, self.trajectory)
        _field_error("sim", self.artefacts.to_array, self.plant, self.sim.Ts,
                     self.sim.resolved(self.artefacts).substeps)  # the delay fits the substep

    # ---- construction by dotted names ---------------------------------------------------------
    @classmethod
    def fields(cls) -> tuple[str, ...]:
        """Every dotted name :meth:`replace` accepts (``artefacts.<stage>`` aliases aside)."""
        names: list[str] = []
        for top in _TOP:
            names.append(top)
            if top in ("plant", "belief"):
                names += [f"{top}.{p}" for p in _PLANT_FIELDS]
            elif top == "sim":
                names += [f"sim.{p}" for p in _SIM_FIELDS]
            elif top == "artefacts":
                names += [f"artefacts.{p}" for p in _ARTEFACT_SCALARS]
                for stage, stage_cls in STAGES.items():
                    names.append(f"artefacts.{stage}")
                    names += [f"artefacts.{stage}.{f.name}" for f in dataclasses.fields(stage_cls)]
        return tuple(names)

    def value(self, name: str) -> Any:
        """The value of the dotted field ``name`` (``belief.*``: of the belief in force;
        ``None`` for a parameter of a stage that is off).

        Raises
        ------
        ValueError
            ``name`` is not one of :meth:`fields`.
        """
        if name not in self.fields():
            raise ValueError(f"unknown scenario field {name!r}; allowed: {_allowed_summary()}")
        obj: Any = self
        for i, part in enumerate(name.split(".")):
            if obj is None:
                return None
            obj = self.belief_params if i == 0 and part == "belief" else getattr(obj, part)
        return obj

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
        """``base`` (default ``Scenario()``) with the dotted-name ``overrides`` applied."""
        return (base if base is not None else cls()).replace(**dict(overrides))

    def replace(self, **changes: Any) -> Scenario:
        """A copy with fields changed by dotted name, e.g. ``replace(**{"plant.k": 20})``.

        Whole fields are applied before their dotted parameters (``artefacts="ideal"`` and
        ``"artefacts.dac.bits"`` together give the ideal profile with a DAC of that width).
        """
        top: dict[str, Any] = {}
        dotted: dict[str, dict[str, Any]] = {}
        for name, value in changes.items():
            head, sep, rest = name.partition(".")
            if head not in _TOP or (sep and head not in ("plant", "belief", "artefacts", "sim")):
                raise ValueError(f"unknown scenario field {name!r}; allowed: {_allowed_summary()}")
            if sep:
                dotted.setdefault(head, {})[rest] = value
            else:
                top[head] = value
        new = _field_error(", ".join(top), dataclasses.replace, self, **top) if top else self
        for head in _TOP:  # plant before belief: a dotted belief starts from the new plant
            if head in dotted:
                value = _dotted(new, head, dotted[head])
                new = _field_error(f"{head}.*", dataclasses.replace, new, **{head: value})
        return new

    # ---- resolved values ------------------------------------------------------------------------
    def resolved(self) -> Scenario:
        """This scenario with ``sim.substeps``, ``belief`` and ``window`` made explicit."""
        sim = self.sim.resolved(self.artefacts)
        belief = self.belief if self.belief is not None else self.plant
        window = self.window if self.window is not None else metric_window(sim.T)
        if sim is self.sim and belief is self.belief and window == self.window:
            return self
        return dataclasses.replace(self, sim=sim, belief=belief, window=window)

    @property
    def belief_params(self) -> PlantParams:
        """The belief in force (``plant`` when ``belief`` is ``None``)."""
        return self.plant if self.belief is None else self.belief

    @property
    def metric_window(self) -> tuple[float, float]:
        """The metric window in force (s)."""
        return self.window if self.window is not None else metric_window(self.sim.T)

    @cached_property
    def reference(self) -> Reference:
        """The trajectory (built and validated once)."""
        return make_reference(self.trajectory)

    @cached_property
    def samples(self) -> np.ndarray:
        """(n+1, 2, 5) reference samples, orders 0..4 at t_k = k Ts (shared: do not modify)."""
        key = _sample_key(self.trajectory, self.sim)
        if key is not None and key in _SAMPLES:
            return _SAMPLES[key]
        samples = self.reference.sample(self.sim.T, self.sim.Ts)
        samples.setflags(write=False)
        if key is not None:
            if len(_SAMPLES) > 32:
                _SAMPLES.clear()
            _SAMPLES[key] = samples
        return samples

    @property
    def paper_trajectory(self) -> int | None:
        """1, 2 or 3 when the trajectory is one of the paper's (its gain column), else None."""
        return paper_trajectory(self.trajectory)

    @property
    def current_limits(self) -> tuple[float, float]:
        """Software current limits (A) per joint from ``artefacts.saturation`` (inf if none)."""
        return self.artefacts.current_limits(self.plant)

    # ---- lane arrays ------------------------------------------------------------------------
    def plant_arrays(self, seeds: Iterable[int]) -> np.ndarray:
        """(N, NP) true plant arrays: mismatch drawn from each run seed, motor friction."""
        return np.array([self.artefacts.true_plant_array(self.plant, int(s)) for s in seeds])

    def artefact_array(self) -> np.ndarray:
        """(NA,) artefact array at the resolved period and substeps."""
        sim = self.sim.resolved(self.artefacts)
        return self.artefacts.to_array(self.plant, sim.Ts, sim.substeps)

    def controller(self, controller: str | Controller, **options: Any) -> Controller:
        """The controller configured with this scenario's belief."""
        ctrl = get_controller(controller, **options)
        belief = self.belief_params
        return ctrl if ctrl.belief == belief else ctrl.replace(belief=belief)

    def lane_inputs(
        self,
        controller: str | Controller,
        gains: Any = "paper",
        seeds: int | Sequence[int] | np.ndarray = 0,
        x0: np.ndarray | None = None,
        check_bounds: bool = True,
    ) -> LaneInputs:
        """Every array the compiled core needs for N lanes of this scenario.

        Parameters
        ----------
        controller
            Registry name or :class:`Controller` (its belief is replaced by the scenario's).
        gains
            (N, G) gain vectors in table units, or one gains spec of
            :meth:`Controller.gains` (``"paper"`` = the column of :attr:`paper_trajectory`),
            broadcast over the seeds.
        seeds
            Run seed(s): one, or (N,) one per lane.
        x0
            Optional (N, 6) per-lane initial states replacing :attr:`x0`.
        check_bounds
            Reject gains outside the tuning bounds.
        """
        ctrl = self.controller(controller)
        if isinstance(gains, np.ndarray) and gains.ndim == 2:
            G = ctrl.spec.check(gains, check_bounds)
        else:
            G = ctrl.gains(gains, self.paper_trajectory, check_bounds)[None, :]
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
        n = max(G.shape[0], seeds.shape[0])
        if G.shape[0] not in (1, n) or seeds.shape[0] not in (1, n):
            raise ValueError(f"{G.shape[0]} gain vectors and {seeds.shape[0]} seeds do not broadcast")
        G, seeds = np.array(np.broadcast_to(G, (n, G.shape[1]))), np.array(np.broadcast_to(seeds, (n,)))
        if x0 is None:
            X0 = np.array(self.x0)
        else:
            X0 = np.asarray(x0, dtype=float)
            if X0.shape != (n, 6) or not np.all(np.isfinite(X0)):
                raise ValueError(f"x0 must be a finite ({n}, 6) array of states, got shape {X0.shape}")
        sim = self.sim.resolved(self.artefacts)
        return LaneInputs(ctrl, G, ctrl.to_si(G), ctrl.options_array(), self.plant_arrays(seeds),
                          ctrl.belief_array(), self.artefact_array(), self.samples, X0, seeds, sim)

    def metrics(self, err: np.ndarray, cmd: np.ndarray, status: Any, t_end: Any) -> dict[str, np.ndarray]:
        """:func:`capri_gym.metrics.compute_metrics` of traces of this scenario (its period,
        metric window and current limits): err (N, n+1, 3) rad, cmd (N, n, 2) A, status and
        t_end (s) per lane (or one lane without the leading axis)."""
        return compute_metrics(err, cmd, status, t_end, self.sim.Ts, self.metric_window,
                               i_max=self.current_limits)

    # ---- provenance ---------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """The resolved scenario as plain data (provenance records)."""
        r = self.resolved()
        return {
            "plant": r.plant.variant_name, "plant_params": r.plant.to_dict(),
            "belief": r.belief_params.variant_name, "belief_params": r.belief_params.to_dict(),
            "artefacts": r.artefacts.name, "artefacts_resolved": r.artefacts.to_dict(),
            "saturation": r.artefacts.saturation, "sim": dataclasses.asdict(r.sim),
            "trajectory": r.reference.describe(), "paper_trajectory": r.paper_trajectory,
            "x0": list(r.x0), "window": list(r.metric_window),
        }


_SAMPLES: dict[Hashable, np.ndarray] = {}


# ---- helpers ------------------------------------------------------------------------------------
def _allowed_summary() -> str:
    return ("plant, plant.<param>, belief, belief.<param>, artefacts, artefacts.<stage>, "
            "artefacts.<stage>.<param>, artefacts.saturation|current_unit_a|delay_s, sim, "
            f"sim.{'|'.join(_SIM_FIELDS)}, trajectory, x0, window (Scenario.fields() lists all)")


def _field_error(name: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, with a failure re-raised as one line naming the field."""
    try:
        return fn(*args, **kwargs)
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        prefix = f"scenario field {name}: "
        raise ValueError(msg if msg.startswith("scenario field") else prefix + msg) from None


def _plant(value: Any, name: str) -> PlantParams:
    if isinstance(value, PlantParams):
        return value
    if isinstance(value, str):
        return _field_error(name, PlantParams.variant, value)
    raise ValueError(f"scenario field {name}: expected PlantParams or a variant name, got {value!r}")


def _x0(value: Any) -> tuple[float, ...]:
    if value is None:
        return (0.0,) * 6
    if isinstance(value, str):
        if value.strip() != "offset":
            raise ValueError(f"scenario field x0: x0={value!r}; allowed: None (rest), 'offset' "
                             "(p12 = p22 = 0.4 rad) or 6 finite values")
        return OFFSET_X0
    a = np.asarray(value, dtype=float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"scenario field x0: x0 must be 6 finite values [p11, p12, p22, p11', p12', "
                         f"p22'] (rad, rad/s), got {value!r}")
    return tuple(float(v) for v in a)


def _window(value: Any, T: float) -> tuple[float, float]:
    w = tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else ()
    if len(w) != 2 or not 0.0 <= w[0] < w[1] <= T:
        raise ValueError(f"scenario field window: need (t0, t1) with 0 <= t0 < t1 <= T={T} s, got {value!r}")
    return w  # type: ignore[return-value]


def _dotted(s: Scenario, head: str, params: dict[str, Any]) -> Any:
    """The new value of field ``head`` with its dotted parameters applied."""
    name = ", ".join(f"{head}.{p}" for p in params)
    if head == "artefacts":
        return _field_error(name, get_profile, s.artefacts, params)
    allowed = _SIM_FIELDS if head == "sim" else _PLANT_FIELDS
    unknown = [p for p in params if p not in allowed]
    if unknown:
        raise ValueError(f"unknown scenario field '{head}.{unknown[0]}'; allowed: "
                         f"{', '.join(f'{head}.{a}' for a in allowed)}")
    if head == "sim":
        return _field_error(name, dataclasses.replace, s.sim, **params)
    base = s.plant if head == "plant" else s.belief_params
    return _field_error(name, base.replace, **params)


def _sample_key(trajectory: Any, sim: SimConfig) -> Hashable | None:
    if isinstance(trajectory, (int, str)) and not isinstance(trajectory, bool):
        return (trajectory, sim.T, sim.Ts)
    return None
