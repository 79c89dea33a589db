"""Closed-loop rollouts of a paper controller on the simulated Capri arm.

:func:`run_scenario` evaluates N gain vectors (and/or N seeds) of one
:class:`capri_gym.Scenario` in one call of the compiled core and returns per-lane metrics:
this is what the tuner uses. :func:`run_scenario_one` is its one-lane case with the full
traces. :func:`rollout_batch` and :func:`rollout` are the same with the scenario given as
keyword arguments (trajectory, duration, initial state, artefacts, plant, sampling):

- the reference is sampled at the control period (orders 0..4);
- the true plant of lane i is ``artefacts.true_plant(plant, seed_i)`` (parameter mismatch
  when the profile has it) with the profile's motor friction in its array; the controller's
  belief stays its own (nominal by default);
- the torque limit is the artefact profile's ``saturation`` (``saturation=`` replaces it);
- metrics come from :func:`capri_gym.metrics.compute_metrics` over 10-20 s (capri-model.md
  section 10), or over the second half of a run shorter than 20 s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from capri_gym.artefacts import ArtefactConfig, get_profile
from capri_gym.artefacts.philox import check_noise
from capri_gym.controllers import Controller, get_controller
from capri_gym.controllers.base import GainsLike
from capri_gym.model.params import PlantParams
from capri_gym.scenario import OFFSET_X0 as _OFFSET
from capri_gym.scenario import LaneInputs, Scenario, metric_window
from capri_gym.sim import BatchResult, SimConfig
from capri_gym.sim.core import REASONS
from capri_gym.sim.tiles import TILE

__all__ = ["rollout", "rollout_batch", "run_scenario", "run_scenario_one", "RolloutResult",
           "BatchRollout", "OFFSET_X0", "metric_window", "BLOCK_BYTES", "lanes_per_block"]

OFFSET_X0 = np.array(_OFFSET)
"""The paper's nonzero initial condition p12(0) = p22(0) = 0.4 rad (section 6 [CHOICE])."""

BLOCK_BYTES = 64 * 2**20
"""Traces that one block of lanes of the metrics-only path may hold (bytes)."""


def lanes_per_block(n_steps: int, budget: int | None = None) -> int:
    """Lanes per call of the core on the metrics-only path (``run_scenario(traces=False)``).

    As many as keep their traces within ``budget`` bytes (the errors and commands, counted
    twice: ``compute_metrics``' temporaries are about as large), in whole tiles, and at least
    one tile per thread.
    ``budget`` defaults to :data:`BLOCK_BYTES`.
    """
    budget = BLOCK_BYTES if budget is None else budget
    per_lane = 2 * 8 * (3 * (n_steps + 1) + 2 * n_steps)
    return max(TILE * numba.get_num_threads(), budget // per_lane // TILE * TILE)


@dataclass(frozen=True, eq=False)
class BatchRollout:
    """Per-lane outcome of :func:`rollout_batch`.

    Attributes
    ----------
    controller
        The controller that ran.
    gains
        (N, G) gains, table units; ``gains_si`` the same in link-side SI.
    seeds
        (N,) run seeds.
    metrics
        ``compute_metrics`` output: arrays of shape (N,) (err1, err2 in 1e-4 rad^2 s, ...).
    result
        The core's traces (:class:`capri_gym.sim.BatchResult`).
    window
        Metric window (s).
    provenance
        The resolved configuration of the run (plain data).
    """

    controller: Controller
    gains: np.ndarray
    gains_si: np.ndarray
    seeds: np.ndarray
    metrics: dict[str, np.ndarray]
    result: BatchResult
    window: tuple[float, float]
    provenance: dict[str, Any]

    @property
    def diverged(self) -> np.ndarray:
        """(N,) bool."""
        return self.result.diverged

    @property
    def reasons(self) -> list[str]:
        """Divergence reason per lane ('' when it ran to the end)."""
        return self.result.reasons()


@dataclass(frozen=True, eq=False)
class RolloutResult:
    """One closed-loop run with its traces (times t_k = k Ts).

    Attributes
    ----------
    t
        (n+1,) sample times (s).
    x, y
        (n+1, 6) true and measured states [p11, p12, p22, p11', p12', p22'] (rad, rad/s).
    tau_cmd, tau
        (n, 2) computed and applied (after saturation) link-side torques (N m) on
        [t_k, t_k+1).
    ic
        (n, 2) computed current commands Ic1, Ic2 (A), the paper's plotted inputs.
    e
        (n+1, 2) tracking errors e11 = p11 - p11d, e12 = p12 - p12d (rad).
    V
        (n,) the controller's Lyapunov function (nan for PD, SLI, SPB).
    err1, err2
        Section-10 errors in the paper's unit 1e-4 rad^2 s; ``err1_si``, ``err2_si`` in
        rad^2 s (nan when the run diverged).
    rms_e12
        RMS of e12 over the metric window (rad).
    max_abs_tau, max_abs_tau_applied
        (2,) peak |tau_cmd| and |tau| per joint over the samples that ran (N m).
    diverged, t_diverged, reason
        Divergence flag, time (s, ``None`` if it ran to the end) and reason.
    metrics
        Every metric of ``compute_metrics`` as Python scalars.
    controller, gains, gains_si, seed, window, provenance
        What ran: controller name, {gain: value} in table units and SI, seed, metric window
        (s), and the resolved configuration.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    ic: np.ndarray
    e: np.ndarray
    V: np.ndarray
    err1: float
    err2: float
    err1_si: float
    err2_si: float
    rms_e12: float
    max_abs_tau: np.ndarray
    max_abs_tau_applied: np.ndarray
    diverged: bool
    t_diverged: float | None
    reason: str
    metrics: dict[str, Any]
    controller: str
    gains: dict[str, float]
    gains_si: dict[str, float]
    seed: int
    window: tuple[float, float]
    provenance: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """Scalars and provenance as JSON-ready plain data."""
        out: dict[str, Any] = {
            "err1": self.err1, "err2": self.err2, "err1_si": self.err1_si, "err2_si": self.err2_si,
            "rms_e12": self.rms_e12, "max_abs_tau": self.max_abs_tau.tolist(),
            "max_abs_tau_applied": self.max_abs_tau_applied.tolist(), "diverged": self.diverged,
            "t_diverged": self.t_diverged, "reason": self.reason,
        }
        out.update({k: v for k, v in self.metrics.items() if k not in out})
        out.update({"controller": self.controller, "gains": self.gains, "gains_si": self.gains_si,
                    "seed": self.seed, "window": list(self.window), **self.provenance})
        return out


def run_scenario(
    scenario: Scenario,
    controller: str | Controller,
    gains: GainsLike | np.ndarray = "paper",
    seeds: int | np.ndarray | list[int] = 0,
    record_full: bool = False,
    check_bounds: bool = True,
    x0: np.ndarray | None = None,
    core: str = "scalar",
    traces: bool = True,
    noise: str = "pcg64",
) -> BatchRollout:
    """Run N lanes of one controller on ``scenario`` in one call of the compiled core.

    Parameters
    ----------
    scenario
        The experiment (plant, belief, artefacts, sampling, trajectory, x0, metric window).
    controller
        Registry name (``pd`` ... ``c4``) or a :class:`Controller` (given the scenario's
        belief).
    gains
        (N, G) matrix of gain vectors in table units (one per lane), or any single gains
        spec of :meth:`Controller.gains` (``"paper"``, ``"paper:1"``, file, dict, vector),
        broadcast over the seeds.
    seeds
        Run seed(s): an int, or (N,) one per lane (noise streams, mismatch draw).
    record_full
        Keep the full traces (states, measurements, torques, V).
    check_bounds
        Reject gains outside the tuning bounds.
    x0
        Optional (N, 6) per-lane initial states replacing ``scenario.x0``.
    core
        The compiled core (:meth:`capri_gym.scenario.LaneInputs.run`): ``"scalar"``
        (default), ``"exact"`` or ``"fast"``; recorded in the provenance when not the default.
    traces
        ``False``: the metrics-only path. The lanes run in blocks of
        :func:`lanes_per_block` (one call of the core each), each block's metrics are
        computed from its traces and the traces dropped, so memory stays bounded whatever N
        (the same metrics, bit for bit: a lane's result does not depend on its batch). The
        result's ``err`` and ``cmd`` are then ``None``; not with ``record_full``.
    noise
        The pot and tach noise generator: ``"pcg64"`` (default, capri-artefacts.md section
        4) or ``"philox"`` (counter-based, :mod:`capri_gym.artefacts.philox`: another random
        sequence with the same statistics, faster in the lane cores where every lane has its
        own seed); recorded in the provenance when not the default.

    Returns
    -------
    BatchRollout
    """
    if record_full and not traces:
        raise ValueError("record_full=True keeps the full traces; it cannot go with traces=False")
    check_noise(noise)
    inputs = scenario.lane_inputs(controller, gains, seeds, x0, check_bounds)
    if traces:
        res = inputs.run(record_full, core, noise)
        metrics = scenario.metrics(res.err, res.cmd, res.status, res.t_end)
    else:
        metrics, res = _metrics_in_blocks(scenario, inputs, core, noise)
    ctrl, sim, art = inputs.controller, inputs.sim, scenario.artefacts
    provenance = {
        **ctrl.describe(), "trajectory": scenario.reference.describe(), "T": sim.T, "Ts": sim.Ts,
        "substeps": sim.substeps, "artefacts": art.name, "saturation": art.saturation,
        "plant": scenario.plant.variant_name, "x0": _x0_label(scenario.x0 if x0 is None else x0),
    }
    if core != "scalar":
        provenance["core"] = core
    if noise != "pcg64":
        provenance["noise"] = noise
    return BatchRollout(ctrl, inputs.gains, inputs.gains_si, inputs.seeds, metrics, res,
                        scenario.metric_window, provenance)


def _metrics_in_blocks(scenario: Scenario, inputs: LaneInputs, core: str,
                       noise: str) -> tuple[dict[str, np.ndarray], BatchResult]:
    """The metrics-only path of :func:`run_scenario`: blocks of lanes, traces dropped."""
    n, size = inputs.seeds.shape[0], lanes_per_block(inputs.sim.n_steps)
    parts, status, t_end = [], [], []
    for lo in range(0, n, size):
        res = inputs.lanes(lo, min(lo + size, n)).run(False, core, noise)
        parts.append(scenario.metrics(res.err, res.cmd, res.status, res.t_end))
        status.append(res.status)
        t_end.append(res.t_end)
        del res  # before the next block allocates its traces
    metrics = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return metrics, BatchResult(None, None, None, np.concatenate(status), np.concatenate(t_end))


def run_scenario_one(
    scenario: Scenario,
    controller: str | Controller,
    gains: GainsLike = "paper",
    seed: int = 0,
) -> RolloutResult:
    """One closed-loop run of ``scenario`` with its traces (see :func:`run_scenario`)."""
    if isinstance(gains, np.ndarray) and gains.ndim != 1:
        raise ValueError(f"rollout takes one gain vector, got shape {gains.shape}; use rollout_batch")
    b = run_scenario(scenario, controller, gains, [seed], record_full=True)
    return _one(b, int(seed))


def rollout_batch(
    controller: str | Controller,
    gains: GainsLike | np.ndarray = "paper",
    traj: Any = 1,
    seeds: int | np.ndarray | list[int] = 0,
    T: float = 20.0,
    x0: Any = None,
    saturation: tuple[float, float] | None | str = "profile",
    artefacts: str | ArtefactConfig = "paper",
    plant: PlantParams | None = None,
    sim: SimConfig | None = None,
    record_full: bool = False,
    check_bounds: bool = True,
    core: str = "scalar",
    noise: str = "pcg64",
    **options: Any,
) -> BatchRollout:
    """Run N lanes of one controller in one call of the compiled core.

    The keyword form of :func:`run_scenario`: the arguments below build the
    :class:`capri_gym.Scenario` (the controller's belief stays its own).

    Parameters
    ----------
    controller
        Registry name (``pd`` ... ``c4``) or a :class:`Controller`.
    gains
        (N, G) matrix of gain vectors in table units (one per lane), or any single gains
        spec of :meth:`Controller.gains` (``"paper"``, ``"paper:1"``, file, dict, vector),
        broadcast over the seeds.
    traj
        Trajectory: 1, 2, 3, a user definition or a Reference (see
        :func:`capri_gym.trajectories.make_reference`).
    seeds
        Run seed(s): an int, or (N,) one per lane (noise streams, mismatch draw).
    T
        Duration (s); replaces ``sim.T``.
    x0
        ``None`` (rest at zero), ``"offset"`` (p12 = p22 = 0.4 rad) or a (6,) / (N, 6) state.
    saturation
        ``"profile"`` (default): the artefact profile's own torque limit (7.5 N m per joint
        in every built-in profile); otherwise link-side limits (N m) per joint, or ``None``
        for none, replacing the profile's.
    artefacts
        Artefact profile name or :class:`capri_gym.artefacts.ArtefactConfig`; default
        ``"paper"`` (case (c) of capri-artefacts.md), ``"ideal"`` for the exact state.
    plant
        Nominal true plant (default :meth:`PlantParams.default`).
    sim
        Sampling and integration (Ts, substeps, divergence bounds).
    record_full
        Keep the full traces (states, measurements, torques, V).
    check_bounds
        Reject gains outside the tuning bounds.
    core, noise
        The compiled core and the noise generator, as :func:`run_scenario`.
    **options
        Controller options (:func:`capri_gym.controllers.get_controller`).

    Returns
    -------
    BatchRollout
    """
    ctrl = get_controller(controller, **options)
    lanes_x0 = x0 if isinstance(x0, (np.ndarray, list, tuple)) and np.ndim(x0) == 2 else None
    scenario = keyword_scenario(ctrl, traj, T, None if lanes_x0 is not None else x0, saturation,
                                artefacts, plant, sim)
    return run_scenario(scenario, ctrl, gains, seeds, record_full, check_bounds,
                        None if lanes_x0 is None else _lane_states(lanes_x0), core, noise=noise)


def rollout(
    controller: str | Controller,
    traj: Any = 1,
    gains: GainsLike = "paper",
    T: float = 20.0,
    x0: Any = None,
    saturation: tuple[float, float] | None | str = "profile",
    seed: int = 0,
    artefacts: str | ArtefactConfig = "paper",
    plant: PlantParams | None = None,
    sim: SimConfig | None = None,
    **options: Any,
) -> RolloutResult:
    """One closed-loop run with its traces; arguments as in :func:`rollout_batch`.

    Examples
    --------
    >>> r = rollout("c4", traj=1, gains="paper", x0="offset")  # doctest: +SKIP
    >>> r.err2, r.diverged                                      # doctest: +SKIP
    """
    ctrl = get_controller(controller, **options)
    scenario = keyword_scenario(ctrl, traj, T, x0, saturation, artefacts, plant, sim)
    return run_scenario_one(scenario, ctrl, gains, seed)


def keyword_scenario(controller: Controller, traj: Any, T: float, x0: Any, saturation: Any,
                     artefacts: str | ArtefactConfig, plant: PlantParams | None,
                     sim: SimConfig | None) -> Scenario:
    """The :class:`Scenario` of :func:`rollout_batch`'s keyword arguments (same meanings).

    The belief is the controller's own; ``T`` replaces ``sim.T``; ``saturation`` (unless
    ``"profile"``) replaces the profile's torque limit.
    """
    art = get_profile(artefacts)
    if saturation != "profile":
        art = dataclasses.replace(art, saturation=None if saturation is None else tuple(saturation))
    return Scenario(plant=PlantParams.default() if plant is None else plant, belief=controller.belief,
                    artefacts=art, sim=dataclasses.replace(sim or SimConfig(), T=float(T)),
                    trajectory=traj, x0=x0)


# ---- helpers ------------------------------------------------------------------------------------
def _one(b: BatchRollout, seed: int) -> RolloutResult:
    full, n = b.result.full[0], b.result.cmd.shape[1]
    Ts = b.provenance["Ts"]
    m = {k: np.asarray(v)[0].item() for k, v in b.metrics.items()}
    tau_cmd, tau = full[:n, 12:14], full[:n, 14:16]
    diverged = bool(b.diverged[0])
    return RolloutResult(
        t=np.arange(n + 1) * Ts, x=full[:, 0:6], y=full[:, 6:12], tau_cmd=tau_cmd, tau=tau,
        ic=b.result.cmd[0], e=b.result.err[0, :, :2], V=full[:n, 16],
        err1=m["err1"], err2=m["err2"], err1_si=m["err1_si"], err2_si=m["err2_si"],
        rms_e12=m["rms_e12"], max_abs_tau=_peak(tau_cmd), max_abs_tau_applied=_peak(tau),
        diverged=diverged, t_diverged=float(b.result.t_end[0]) if diverged else None,
        reason=REASONS[int(b.result.status[0])], metrics=m, controller=b.controller.name,
        gains=b.controller.spec.as_dict(b.gains[0]), gains_si=b.controller.spec.as_dict(b.gains_si[0]),
        seed=seed, window=b.window, provenance=b.provenance,
    )


def _lane_states(x0: Any) -> np.ndarray:
    a = np.asarray(x0, dtype=float)
    if a.ndim != 2 or a.shape[1] != 6 or not np.all(np.isfinite(a)):
        raise ValueError(f"x0 must be a finite (6,) or (N, 6) state, got shape {a.shape}")
    return a


def _x0_label(x0: Any) -> Any:
    a = np.asarray(x0, dtype=float)
    if a.shape == (6,) and not a.any():
        return "zero"
    if a.shape == (6,) and np.array_equal(a, OFFSET_X0):
        return "offset"
    return a.tolist()


def _peak(tau: np.ndarray) -> np.ndarray:
    a = np.abs(tau)
    return np.where(np.isfinite(a), a, 0.0).max(axis=0, initial=0.0)
