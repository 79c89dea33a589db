"""Closed-loop rollouts of a paper controller on the simulated Capri arm.

:func:`rollout_batch` evaluates N gain vectors (and/or N seeds) in one call of the compiled
core (:func:`capri_gym.sim.run_batch`) and returns per-lane metrics: this is what the tuner
uses. :func:`rollout` is its one-lane case with the full traces. Both share one setup:

- the reference is sampled at the control period (orders 0..4);
- the true plant of lane i is ``artefacts.true_plant(plant, seed_i)`` (parameter mismatch
  when the profile has it) with the profile's motor friction in its array; the controller's
  belief stays its own (nominal by default);
- the torque limit of the artefact profile is replaced by ``saturation``;
- metrics come from :func:`capri_gym.metrics.compute_metrics` over 10-20 s (capri-model.md
  section 10), or over the second half of a run shorter than 20 s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capri_gym.artefacts import ArtefactConfig, get_profile
from capri_gym.controllers import Controller, get_controller
from capri_gym.controllers.base import GainsLike
from capri_gym.metrics import compute_metrics
from capri_gym.model.dynamics import plant_array
from capri_gym.model.params import PlantParams
from capri_gym.sim import BatchResult, SimConfig, run_batch
from capri_gym.sim.core import REASONS
from capri_gym.trajectories import make_reference

__all__ = ["rollout", "rollout_batch", "RolloutResult", "BatchRollout", "OFFSET_X0", "metric_window"]

OFFSET_X0 = np.array([0.0, 0.4, 0.4, 0.0, 0.0, 0.0])
"""The paper's nonzero initial condition p12(0) = p22(0) = 0.4 rad (section 6 [CHOICE])."""

_PAPER_TRAJ = {"1": 1, "2": 2, "3": 3, "traj1": 1, "traj2": 2, "traj3": 3}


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


def metric_window(T: float) -> tuple[float, float]:
    """The error window: 10-20 s (section 10), or (T/2, T) for runs shorter than 20 s."""
    return (10.0, 20.0) if T >= 20.0 else (0.5 * T, T)


def rollout_batch(
    controller: str | Controller,
    gains: GainsLike | np.ndarray = "paper",
    traj: Any = 1,
    seeds: int | np.ndarray | list[int] = 0,
    T: float = 20.0,
    x0: Any = None,
    saturation: tuple[float, float] | None | str = (7.5, 7.5),
    artefacts: str | ArtefactConfig = "paper",
    plant: PlantParams | None = None,
    sim: SimConfig | None = None,
    record_full: bool = False,
    check_bounds: bool = True,
    **options: Any,
) -> BatchRollout:
    """Run N lanes of one controller in one call of the compiled core.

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
        Link-side torque limits (N m) per joint, ``None`` for none, or ``"profile"`` to keep
        the artefact profile's own limit; otherwise it replaces the profile's.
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
    **options
        Controller options (:func:`capri_gym.controllers.get_controller`).

    Returns
    -------
    BatchRollout
    """
    ctrl = get_controller(controller, **options)
    ref = make_reference(traj)
    paper_traj = _paper_traj(traj, ref)
    G = _gain_matrix(ctrl, gains, paper_traj, check_bounds)
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    n = max(G.shape[0], seeds.shape[0])
    if G.shape[0] not in (1, n) or seeds.shape[0] not in (1, n):
        raise ValueError(f"{G.shape[0]} gain vectors and {seeds.shape[0]} seeds do not broadcast")
    G, seeds = np.broadcast_to(G, (n, G.shape[1])), np.broadcast_to(seeds, (n,))
    art = get_profile(artefacts)
    if saturation != "profile":
        art = dataclasses.replace(art, saturation=None if saturation is None else tuple(saturation))
    sim = dataclasses.replace(sim or SimConfig(), T=float(T)).resolved(art)
    plant = PlantParams.default() if plant is None else plant
    P = np.array([plant_array(art.true_plant(plant, int(s)), art.friction) for s in seeds])
    A = art.to_array(plant, sim.Ts, sim.substeps)
    samples = ref.sample(sim.T, sim.Ts)
    G_si = ctrl.to_si(G)
    res = run_batch(ctrl.cid, G_si, ctrl.options_array(), P, ctrl.belief_array(), A, samples,
                    _initial_state(x0, n), seeds, sim, record_full)
    window = metric_window(sim.T)
    metrics = compute_metrics(res.err, res.cmd, res.status, res.t_end, sim.Ts, window,
                              i_max=art.current_limits(plant))
    provenance = {
        **ctrl.describe(), "trajectory": ref.describe(), "T": sim.T, "Ts": sim.Ts,
        "substeps": sim.substeps, "artefacts": art.name, "saturation": art.saturation,
        "plant": plant.variant_name, "x0": _x0_label(x0),
    }
    return BatchRollout(ctrl, np.array(G), G_si, np.array(seeds), metrics, res, window, provenance)


def rollout(
    controller: str | Controller,
    traj: Any = 1,
    gains: GainsLike = "paper",
    T: float = 20.0,
    x0: Any = None,
    saturation: tuple[float, float] | None | str = (7.5, 7.5),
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
    if isinstance(gains, np.ndarray) and gains.ndim != 1:
        raise ValueError(f"rollout takes one gain vector, got shape {gains.shape}; use rollout_batch")
    b = rollout_batch(controller, gains, traj, [seed], T, x0, saturation, artefacts, plant, sim,
                      record_full=True, **options)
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
        seed=int(seed), window=b.window, provenance=b.provenance,
    )


# ---- helpers ------------------------------------------------------------------------------------
def _paper_traj(traj: Any, ref: Any) -> int | None:
    """The paper trajectory (1-3) whose gain column "paper" means, or None."""
    if isinstance(traj, (int, np.integer)) and not isinstance(traj, bool):
        return int(traj) if traj in (1, 2, 3) else None
    key = traj.strip() if isinstance(traj, str) else getattr(ref, "name", None)
    return _PAPER_TRAJ.get(key) if isinstance(key, str) else None


def _gain_matrix(ctrl: Controller, gains: Any, traj: int | None, check_bounds: bool) -> np.ndarray:
    if isinstance(gains, np.ndarray) and gains.ndim == 2:
        return ctrl.spec.check(gains, check_bounds)
    return ctrl.gains(gains, traj, check_bounds)[None, :]


def _initial_state(x0: Any, n: int) -> np.ndarray:
    if x0 is None:
        return np.zeros(6)
    if isinstance(x0, str):
        if x0 != "offset":
            raise ValueError(f"x0={x0!r}: use None (rest), 'offset' (p12 = p22 = 0.4 rad) or a state")
        return OFFSET_X0.copy()
    a = np.asarray(x0, dtype=float)
    if a.shape not in ((6,), (n, 6)) or not np.all(np.isfinite(a)):
        raise ValueError(f"x0 must be a finite (6,) or ({n}, 6) state, got shape {a.shape}")
    return a


def _x0_label(x0: Any) -> Any:
    if x0 is None or isinstance(x0, str):
        return x0 or "zero"
    return np.asarray(x0, dtype=float).tolist()


def _peak(tau: np.ndarray) -> np.ndarray:
    a = np.abs(tau)
    return np.where(np.isfinite(a), a, 0.0).max(axis=0, initial=0.0)
