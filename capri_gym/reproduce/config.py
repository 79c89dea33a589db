"""The reproduction's configuration (``configs/reproduce.yaml``) and its run matrix.

:func:`load_repro_config` reads the file strictly (unknown keys are errors) into a frozen
:class:`ReproConfig`; :func:`plan` expands it into the list of :class:`Run` to simulate, one
per distinct gain vector: a column whose paper gains equal another column's on the same
trajectory (e.g. SPB, whose Table 5 is the same for every trajectory) is run once and
:func:`plan` records it as an alias.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.config import check_keys, load_config
from capri_gym.controllers import get_controller, reported_controllers

__all__ = ["Run", "TransientConfig", "ReproConfig", "load_repro_config", "plan", "Plan", "FAILED"]

FAILED = "x"
"""The paper's mark for a run it could not stabilise (also used in ``references``)."""

_TOP = ("experiment", "paper", "figures", "references", "scorecard", "suspects")
_EXPERIMENT = ("controllers", "trajectories", "gains", "T", "saturation", "artefacts", "seeds",
               "fail_fraction", "transient", "extra")
_TRANSIENT = ("controllers", "trajectory", "tolerance", "figure_T")
_EXTRA = ("controller", "trajectory", "gains", "saturation", "artefacts", "note")


@dataclass(frozen=True)
class Run:
    """One simulated column of one controller (all its seeds run in the same batched call).

    Attributes
    ----------
    controller
        Registry name (``pd`` ... ``c4``).
    traj
        Trajectory 1, 2 or 3.
    gains
        The paper's gain column used (1, 2 or 3; ``traj`` = re-tuned, 1 = bracketed values).
    x0
        ``"zero"`` (rest) or ``"offset"`` (p12(0) = p22(0) = 0.4 rad).
    saturation
        Link-side torque limits (N m), ``None`` for none.
    extra
        Index into ``experiment.extra`` for a run outside the paper's matrix, else ``None``.
    """

    controller: str
    traj: int
    gains: int
    x0: str = "zero"
    saturation: tuple[float, float] | None = (7.5, 7.5)
    extra: int | None = None

    @property
    def column(self) -> str:
        """``"traj/gains"``, the key of Tables 1-2 and of the references."""
        return f"{self.traj}/{self.gains}"

    @property
    def label(self) -> str:
        """A unique file-name-safe label, e.g. ``c3_t2_g1``, ``pd_t1_g1_offset``."""
        tail = "" if self.x0 == "zero" else f"_{self.x0}"
        tail += "" if self.extra is None else f"_extra{self.extra}"
        return f"{self.controller}_t{self.traj}_g{self.gains}{tail}"


@dataclass(frozen=True)
class TransientConfig:
    """The nonzero-initial-state experiment of Figs 21-32 (``experiment.transient``)."""

    controllers: tuple[str, ...] = field(default_factory=reported_controllers)
    trajectory: int = 1
    tolerance: float = 0.02
    figure_T: float = 2.0


@dataclass(frozen=True)
class ReproConfig:
    """Everything ``capri reproduce`` needs, as read from the YAML file.

    Attributes
    ----------
    controllers, trajectories
        The matrix rows and trajectories.
    gains
        Gain columns per trajectory: ``"own"`` (the trajectory's column) and/or ``1``.
    T, saturation
        Run length (s) and link-side torque limits (N m, ``None`` = none).
    artefacts
        Artefact profiles (cases) to run, e.g. ``("ideal", "paper")``.
    seeds
        Seeds 0..seeds-1 for profiles with random stages (others run seed 0).
    fail_fraction
        A column counts as failed when at least this fraction of its seeds failed.
    transient
        The nonzero-initial-state experiment.
    extra
        Runs outside the matrix: ``(Run, note, cases)``; ``cases`` = the artefact profiles
        it runs in (``None``: every case).
    paper, figures, references, scorecard, suspects
        The paper's Tables 1-2, its figure numbers, the specifications' reference values,
        the scorecard thresholds and the first suspects (plain data, see the YAML file).
    source
        The file it was read from.
    """

    controllers: tuple[str, ...]
    trajectories: tuple[int, ...]
    gains: tuple[str | int, ...]
    T: float
    saturation: tuple[float, float] | None
    artefacts: tuple[str, ...]
    seeds: int
    fail_fraction: float
    transient: TransientConfig
    extra: tuple[tuple[Run, str, tuple[str, ...] | None], ...]
    paper: Mapping[str, Any] = field(default_factory=dict)
    figures: Mapping[str, Any] = field(default_factory=dict)
    references: Mapping[str, Any] = field(default_factory=dict)
    scorecard: Mapping[str, float] = field(default_factory=dict)
    suspects: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    source: str = ""

    def replace(self, **changes: Any) -> ReproConfig:
        """A validated copy with fields changed (e.g. ``artefacts``, ``seeds``, ``T``)."""
        return _validated(dataclasses.replace(self, **changes))

    def runs_in(self, run: Run, case: str) -> bool:
        """Whether ``run`` runs in ``case`` (extra runs may be limited to some cases)."""
        cases = None if run.extra is None else self.extra[run.extra][2]
        return cases is None or case in cases

    def seeds_for(self, random: bool) -> np.ndarray:
        """The seeds of a case: 0..seeds-1 when the profile draws random numbers, else [0]."""
        return np.arange(self.seeds if random else 1, dtype=np.int64)


@dataclass(frozen=True)
class Plan:
    """The runs of one case and the columns that reuse another column's run.

    Attributes
    ----------
    runs
        Runs to simulate, in matrix order.
    aliases
        ``(controller, column) -> column`` for columns whose gains equal the target's.
    """

    runs: tuple[Run, ...]
    aliases: Mapping[tuple[str, str], str]

    def resolve(self, controller: str, column: str) -> str:
        """The column whose run holds the numbers of ``column``."""
        return self.aliases.get((controller, column), column)


def load_repro_config(path: str | Path | None = None) -> ReproConfig:
    """Read ``configs/reproduce.yaml`` (or ``path``) strictly.

    Raises
    ------
    ValueError
        Unknown or missing keys, unknown controllers, bad values.
    """
    data = load_config(path or "reproduce")
    check_keys(data, _TOP, "top-level key(s) of the reproduce config")
    exp = data.get("experiment") or {}
    check_keys(exp, _EXPERIMENT, "key(s) of experiment")
    missing = sorted(set(_EXPERIMENT) - set(exp) - {"extra"})
    if missing:
        raise ValueError(f"experiment is missing key(s) {missing}")
    tr = exp["transient"] or {}
    check_keys(tr, _TRANSIENT, "key(s) of experiment.transient")
    extra = []
    for i, e in enumerate(exp.get("extra") or []):
        check_keys(e, _EXTRA, f"key(s) of experiment.extra[{i}]")
        run = Run(str(e["controller"]), int(e["trajectory"]), int(e["gains"]),
                  saturation=_saturation(e.get("saturation")), extra=i)
        cases = e.get("artefacts")
        extra.append((run, str(e.get("note", "")), None if cases is None else tuple(str(c) for c in cases)))
    cfg = ReproConfig(
        controllers=tuple(str(c) for c in exp["controllers"]),
        trajectories=tuple(int(t) for t in exp["trajectories"]),
        gains=tuple(g if g == "own" else int(g) for g in exp["gains"]),
        T=float(exp["T"]), saturation=_saturation(exp["saturation"]),
        artefacts=tuple(str(a) for a in exp["artefacts"]), seeds=int(exp["seeds"]),
        fail_fraction=float(exp["fail_fraction"]),
        transient=TransientConfig(tuple(str(c) for c in tr.get("controllers", ())),
                                  int(tr.get("trajectory", 1)), float(tr.get("tolerance", 0.02)),
                                  float(tr.get("figure_T", 2.0))),
        extra=tuple(extra), paper=data.get("paper") or {}, figures=data.get("figures") or {},
        references=data.get("references") or {},
        scorecard={k: float(v) for k, v in (data.get("scorecard") or {}).items()},
        suspects=data.get("suspects") or {}, source=str(path or "configs/reproduce.yaml"),
    )
    return _validated(cfg)


def plan(cfg: ReproConfig) -> Plan:
    """The runs of one case: matrix columns (deduplicated), transient runs, extra runs."""
    runs: list[Run] = []
    aliases: dict[tuple[str, str], str] = {}
    for name in cfg.controllers:
        ctrl = get_controller(name)
        for traj in cfg.trajectories:
            seen: dict[tuple[float, ...], int] = {}
            for g in cfg.gains:
                col = traj if g == "own" else int(g)
                key = tuple(ctrl.gains(f"paper:{col}").tolist())
                if key in seen:
                    if seen[key] != col:
                        aliases[(name, f"{traj}/{col}")] = f"{traj}/{seen[key]}"
                    continue
                seen[key] = col
                runs.append(Run(name, traj, col, saturation=cfg.saturation))
    t = cfg.transient
    for name in t.controllers:
        zero = Run(name, t.trajectory, t.trajectory, saturation=cfg.saturation)
        if zero not in runs:
            runs.append(zero)
        runs.append(dataclasses.replace(zero, x0="offset"))
    runs.extend(run for run, *_ in cfg.extra)
    return Plan(tuple(runs), aliases)


# ---- helpers ------------------------------------------------------------------------------------
def _saturation(value: Any) -> tuple[float, float] | None:
    if value is None or value == "none":
        return None
    s = tuple(float(v) for v in value)
    if len(s) != 2 or not all(v > 0 for v in s):
        raise ValueError(f"saturation must be null or two positive torques (N m), got {value!r}")
    return s  # type: ignore[return-value]


def _validated(cfg: ReproConfig) -> ReproConfig:
    names = set(cfg.controllers) | set(cfg.transient.controllers) | {r.controller for r, *_ in cfg.extra}
    for name in sorted(names):
        get_controller(name)  # raises with the list of valid names
    trajs = set(cfg.trajectories) | {cfg.transient.trajectory} | {r.traj for r, *_ in cfg.extra}
    if not trajs <= {1, 2, 3}:
        raise ValueError(f"trajectories must be 1, 2 or 3 (the paper's), got {sorted(trajs)}")
    if not cfg.gains or any(g != "own" and g not in (1, 2, 3) for g in cfg.gains):
        raise ValueError(f"gains must list 'own' and/or paper columns 1-3, got {cfg.gains}")
    if not cfg.artefacts:
        raise ValueError("artefacts must name at least one profile")
    if cfg.seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {cfg.seeds}")
    if not 0.0 < cfg.fail_fraction <= 1.0:
        raise ValueError(f"fail_fraction must be in (0, 1], got {cfg.fail_fraction}")
    if not (cfg.T > 0 and cfg.transient.tolerance > 0 and 0 < cfg.transient.figure_T <= cfg.T):
        raise ValueError("T, transient.tolerance must be > 0 and 0 < transient.figure_T <= T")
    return cfg
