"""The study file (``configs/studies/<name>.yaml``): schema, strict validation, points.

A study varies fields of a :class:`capri_gym.Scenario` by their dotted names and evaluates
controllers at every point, with the paper's gains frozen and with gains re-tuned at the
point. The file holds only data::

    title: Joint stiffness
    question: "..."                 # quoted from the paper
    scenario: {}                    # dotted overrides applied at every point
    sweeps:                         # or `axes:` + `design:` for one sweep
      - name: k
        design: grid                # grid | oat (one axis at a time) | morris | sobol | random
        axes:
          plant.k: {log: [5, 500], points: 13}        # a log grid
          # plant.k: [5, 10, 20]                      # a list
          # plant.k: {linear: [a, b], points: n}      # a linear grid
          # plant.k: {range: [0.7, 1.3], relative: true}  # bounds for morris/sobol/random
        draws: 200                  # morris: trajectories; sobol: base samples; random: draws
        seed: 0
    nominal: {plant.k: 50.0}        # the rig's point, marked in figures
    controllers: [pd, sli, ...]
    trajectories: [1, 2, 3]
    artefacts: [ideal, paper]
    seeds: 8                        # evaluation seeds 0..7 (deterministic profiles: seed 0)
    gains:
      frozen: paper:1               # the paper's trajectory-1 gains, frozen at every point
      retune: {trials: 24, batch_size: 12, seeds: 2, sampler: tpe}   # or null
    quick: {...}                    # keys replaced for ``--quick`` (few points, small budgets)

Every key is checked; an unknown key, a field the Scenario does not have or a value it
rejects is a one-line ``ValueError`` before anything runs (:func:`load_study` builds every
point's scenario). An axis value is absolute unless the axis says ``relative: true``, when it
multiplies the field's value in the base scenario. A few axes are derived (:data:`DERIVED`):
one value sets several scenario fields, e.g. an incremental encoder in place of the
potentiometer.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.config import check_keys, config_dir, load_config
from capri_gym.controllers.base import CONTROLLER_NAMES
from tuning.objective import ObjectiveConfig
from tuning.storage import parse_storage

__all__ = [
    "Axis",
    "Sweep",
    "Retune",
    "StudySpec",
    "Point",
    "load_study",
    "parse_study",
    "study_path",
    "DERIVED",
    "DESIGNS",
]

DESIGNS = ("grid", "oat", "morris", "sobol", "random")
_TOP_KEYS = (
    "title",
    "question",
    "scenario",
    "sweeps",
    "axes",
    "design",
    "draws",
    "seed",
    "nominal",
    "controllers",
    "trajectories",
    "artefacts",
    "seeds",
    "gains",
    "quick",
    "report",
)
_SWEEP_KEYS = ("name", "design", "axes", "draws", "seed")
_AXIS_KEYS = ("values", "log", "linear", "points", "range", "relative", "label")
_GAIN_KEYS = ("frozen", "retune")
_RETUNE_KEYS = ("trials", "batch_size", "seeds", "sampler", "storage", "objective", "restarts")


def _encoder_p12(lines: float) -> dict[str, Any]:
    """An incremental encoder of ``lines`` per revolution (x4) on p12 in place of the
    potentiometer: the potentiometer's chain with no noise and a quantisation step of
    2 pi / (4 lines) rad (its 16-bit ADC spans the travel, so the travel is set to 2^16 steps)."""
    if not (isinstance(lines, (int, float)) and not isinstance(lines, bool) and lines > 0):
        raise ValueError(f"sensors.p12_encoder_lines must be > 0, got {lines!r}")
    step_deg = 360.0 / (4.0 * float(lines))
    return {
        "artefacts.potentiometer.sigma": 0.0,
        "artefacts.potentiometer.bits": 16,
        "artefacts.potentiometer.travel_deg": step_deg * 2.0**16,
    }


def _period(Ts: float) -> dict[str, Any]:
    """Control period ``Ts`` (s) with RK4 substeps of at most 0.5 ms (at least 2, as at 1 ms)."""
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not 0 < Ts <= 0.1:
        raise ValueError(f"sim.period must be a period in (0, 0.1] s, got {Ts!r}")
    return {"sim.Ts": float(Ts), "sim.substeps": max(2, math.ceil(float(Ts) / 0.5e-3 - 1e-9))}


DERIVED: dict[str, Callable[[Any], dict[str, Any]]] = {
    "sensors.p12_encoder_lines": _encoder_p12,
    "sim.period": _period,
}
"""Axes that set several scenario fields from one value: name -> value -> {field: value}."""


@dataclass(frozen=True)
class Axis:
    """One varied field.

    Attributes
    ----------
    field
        Dotted Scenario field (``plant.k``) or a :data:`DERIVED` axis name.
    values
        The grid (grid and oat designs), absolute or relative.
    bounds
        (low, high) for sampled designs (morris, sobol, random), else ``None``.
    log
        Log-spaced (figures use a log axis).
    relative
        Values multiply the field's value in the base scenario.
    label
        Axis label for figures and tables.
    """

    field: str
    values: tuple[Any, ...] = ()
    bounds: tuple[float, float] | None = None
    log: bool = False
    relative: bool = False
    label: str = ""


@dataclass(frozen=True)
class Sweep:
    """Axes combined by one design."""

    name: str
    design: str
    axes: tuple[Axis, ...]
    draws: int = 0
    seed: int = 0


@dataclass(frozen=True)
class Retune:
    """Budget and settings of the re-tuning at every point (the tuner of :mod:`tuning.engine`).

    Attributes
    ----------
    trials
        Trials per (point, controller, trajectory, profile), the enqueued start gains included.
    batch_size
        Trials asked at once (one batched evaluator call of batch x seeds lanes).
    seeds
        Number of tuning seeds, taken after the evaluation seeds (never one of them;
        deterministic profiles use seed 0 only).
    sampler
        ``tpe``, ``cma`` (the engine's CMA-ES), ``cmaes`` (Optuna's) or ``random``.
    storage
        ``None`` (in memory: the point cache is what persists), or an Optuna storage URL of
        :func:`tuning.storage.parse_storage` (SQLite, journal, PostgreSQL) holding every
        point's study under its own name.
    objective
        Weights of the tuning objective (:class:`tuning.objective.ObjectiveConfig`).
    restarts
        Independent searches per cell, each with its own sampler seed (batched together): the
        cell's re-tuned gains are the restart with the best tuning objective, and every
        restart is evaluated on the evaluation seeds, for the interval over restarts and seeds.
    """

    trials: int = 24
    batch_size: int = 12
    seeds: int = 2
    sampler: str = "tpe"
    storage: str | None = None
    objective: ObjectiveConfig = ObjectiveConfig()
    restarts: int = 1


@dataclass(frozen=True)
class Point:
    """One point of a study.

    Attributes
    ----------
    sweep
        Name of its sweep.
    index
        Position: grid indices per axis (grid, oat), or the draw number (sampled designs).
    values
        {axis field: value as given (relative factor or absolute)}.
    overrides
        The dotted Scenario overrides of the point (derived and relative axes resolved).
    """

    sweep: str
    index: tuple[int, ...]
    values: dict[str, Any]
    overrides: dict[str, Any]

    @property
    def key(self) -> str:
        """A stable label, e.g. ``k[3]``."""
        return f"{self.sweep}[{','.join(map(str, self.index))}]"


@dataclass(frozen=True)
class StudySpec:
    """A validated study file (see the module docstring)."""

    name: str
    title: str
    question: str
    scenario: dict[str, Any]
    sweeps: tuple[Sweep, ...]
    nominal: dict[str, Any]
    controllers: tuple[str, ...]
    trajectories: tuple[Any, ...]
    artefacts: tuple[str, ...]
    seeds: tuple[int, ...]
    frozen: str = "paper:1"
    retune: Retune | None = None
    report: dict[str, Any] = dataclasses.field(default_factory=dict)
    quick: bool = False
    source: dict[str, Any] = dataclasses.field(default_factory=dict, compare=False)

    def points(self) -> list[Point]:
        """Every point of every sweep, in file order."""
        return [p for s in self.sweeps for p in _expand(s, self)]


def study_path(name: str | Path) -> Path:
    """``configs/studies/<name>.yaml``, or ``name`` itself when it is a YAML file."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    path = config_dir() / "studies" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(q.stem for q in (config_dir() / "studies").glob("*.yaml"))
        raise ValueError(f"unknown study {str(name)!r}; allowed: {', '.join(known)} or a study file (.yaml)")
    return path


def load_study(
    name: str | Path, quick: bool = False, check: Callable[[StudySpec, Sequence[Point]], None] | None = None
) -> StudySpec:
    """Read and validate a study file; ``check`` (the engine's) builds every point's scenario.

    Raises
    ------
    ValueError
        One line naming the bad key or value and what is allowed.
    """
    path = study_path(name)
    spec = parse_study(load_config(path), Path(path).stem, quick)
    if check is not None:
        check(spec, spec.points())
    return spec


def parse_study(data: Mapping[str, Any], name: str, quick: bool = False) -> StudySpec:
    """A :class:`StudySpec` from the file's mapping (``quick`` applies its ``quick:`` keys)."""
    data = dict(data)
    check_keys(data, _TOP_KEYS, f"key(s) of study {name!r}")
    raw = dict(data)
    if quick:
        q = data.get("quick") or {}
        _mapping(q, f"study {name!r}: quick")
        check_keys(q, [k for k in _TOP_KEYS if k != "quick"], f"key(s) of study {name!r} quick")
        data = _merge(data, q)
    where = f"study {name!r}"
    if "sweeps" in data and "axes" in data:
        raise ValueError(f"{where}: give either sweeps or axes (+ design), not both")
    sweeps_raw = data.get("sweeps")
    if sweeps_raw is None:
        sweeps_raw = [
            {
                "name": "main",
                "design": data.get("design", "grid"),
                "axes": data.get("axes"),
                **{k: data[k] for k in ("draws", "seed") if k in data},
            }
        ]
    elif any(k in data for k in ("design", "draws", "seed")):
        raise ValueError(f"{where}: design, draws and seed belong inside each sweep")
    if not isinstance(sweeps_raw, list) or not sweeps_raw:
        raise ValueError(f"{where}: sweeps must be a non-empty list, got {sweeps_raw!r}")
    sweeps = tuple(_sweep(s, i, where) for i, s in enumerate(sweeps_raw))
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: sweep names must be unique, got {names}")
    retune = _retune(data.get("gains", {}), where)
    if retune is not None and any(s.design in ("morris", "sobol", "random") for s in sweeps):
        raise ValueError(
            f"{where}: gains.retune needs grid or oat sweeps (a nearest tuned neighbour); "
            "allowed: retune: null with morris, sobol or random"
        )
    return StudySpec(
        name=name,
        title=_text(data.get("title", name), f"{where}: title"),
        question=_text(data.get("question", ""), f"{where}: question"),
        scenario=dict(_mapping(data.get("scenario") or {}, f"{where}: scenario")),
        sweeps=sweeps,
        nominal=dict(_mapping(data.get("nominal") or {}, f"{where}: nominal")),
        controllers=_controllers(data.get("controllers", list(CONTROLLER_NAMES)), where),
        trajectories=_list(data.get("trajectories", [1]), f"{where}: trajectories"),
        artefacts=tuple(str(a) for a in _list(data.get("artefacts", ["paper"]), f"{where}: artefacts")),
        seeds=_seeds(data.get("seeds", 8), f"{where}: seeds"),
        frozen=_frozen(data.get("gains", {}), where),
        retune=retune,
        report=dict(_mapping(data.get("report") or {}, f"{where}: report")),
        quick=quick,
        source=raw,
    )


# ---- parts ------------------------------------------------------------------------------------
def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if k == "gains" and isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            g = dict(out[k])
            for gk, gv in v.items():
                g[gk] = {**g[gk], **gv} if isinstance(gv, Mapping) and isinstance(g.get(gk), Mapping) else gv
            out[k] = g
        elif k == "axes" and "sweeps" in out and "sweeps" not in over:
            raise ValueError("quick: axes cannot replace sweeps; give quick: sweeps")
        else:
            out[k] = v
    return out


def _mapping(v: Any, what: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise ValueError(f"{what} must be a mapping, got {v!r}")
    return v


def _text(v: Any, what: str) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{what} must be text, got {v!r}")
    return v.strip()


def _list(v: Any, what: str) -> tuple[Any, ...]:
    if not isinstance(v, list) or not v:
        raise ValueError(f"{what} must be a non-empty list, got {v!r}")
    return tuple(v)


def _int(v: Any, what: str, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{what} must be an integer >= {low}, got {v!r}")
    return v


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def _controllers(v: Any, where: str) -> tuple[str, ...]:
    names = _list(v, f"{where}: controllers")
    bad = [c for c in names if c not in CONTROLLER_NAMES]
    if bad:
        raise ValueError(f"{where}: unknown controller(s) {bad}; allowed: {', '.join(CONTROLLER_NAMES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: controllers listed twice: {list(names)}")
    return tuple(str(c) for c in names)


def _seeds(v: Any, what: str) -> tuple[int, ...]:
    if isinstance(v, list):
        seeds = tuple(_int(s, f"{what} entry", 0) for s in v)
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"{what} must be distinct integers >= 0, got {v!r}")
        return seeds
    return tuple(range(_int(v, what, 1)))


def _frozen(gains: Any, where: str) -> str:
    g = _mapping(gains, f"{where}: gains")
    check_keys(g, _GAIN_KEYS, f"key(s) of {where}: gains")
    frozen = g.get("frozen", "paper:1")
    if frozen not in ("paper", "paper:1", "paper:2", "paper:3"):
        raise ValueError(
            f"{where}: gains.frozen={frozen!r}; allowed: paper (the trajectory's own column), "
            "paper:1, paper:2, paper:3"
        )
    return str(frozen)


def _retune(gains: Any, where: str) -> Retune | None:
    g = _mapping(gains, f"{where}: gains")
    r = g.get("retune")
    if r is None or r is False:
        return None
    r = _mapping(r, f"{where}: gains.retune")
    check_keys(r, _RETUNE_KEYS, f"key(s) of {where}: gains.retune")
    sampler = r.get("sampler", "tpe")
    if sampler not in ("tpe", "cma", "cmaes", "random"):
        raise ValueError(f"{where}: gains.retune.sampler={sampler!r}; allowed: tpe, cma, cmaes, random")
    storage = r.get("storage")
    if storage is not None:
        parse_storage(str(storage))
    trials = _int(r.get("trials", 24), f"{where}: gains.retune.trials", 1)
    return Retune(
        trials=trials,
        batch_size=_int(r.get("batch_size", 12), f"{where}: gains.retune.batch_size", 1),
        seeds=_int(r.get("seeds", 2), f"{where}: gains.retune.seeds", 1),
        sampler=str(sampler),
        storage=None if storage is None else str(storage),
        objective=ObjectiveConfig.from_mapping(r.get("objective")),
        restarts=_int(r.get("restarts", 1), f"{where}: gains.retune.restarts", 1),
    )


def _sweep(s: Any, i: int, where: str) -> Sweep:
    s = _mapping(s, f"{where}: sweep {i}")
    check_keys(s, _SWEEP_KEYS, f"key(s) of {where}: sweep {i}")
    name = str(s.get("name", f"s{i}"))
    w = f"{where}: sweep {name!r}"
    design = s.get("design", "grid")
    if design not in DESIGNS:
        raise ValueError(f"{w}: design={design!r}; allowed: {', '.join(DESIGNS)}")
    axes_raw = _mapping(s.get("axes"), f"{w}: axes") if s.get("axes") is not None else None
    if not axes_raw:
        raise ValueError(f"{w}: axes must name at least one dotted scenario field")
    sampled = design in ("morris", "sobol", "random")
    axes = tuple(_axis(f, v, sampled, w) for f, v in axes_raw.items())
    draws = s.get("draws", 0)
    if sampled:
        draws = _int(draws, f"{w}: draws", 2)
        if design == "sobol" and draws & (draws - 1):
            raise ValueError(f"{w}: sobol draws must be a power of 2, got {draws}")
    elif "draws" in s:
        raise ValueError(f"{w}: draws applies to morris, sobol and random designs, not {design}")
    seed = _int(s.get("seed", 0), f"{w}: seed", 0)
    return Sweep(name, design, axes, int(draws), seed)


def _axis(field: str, v: Any, sampled: bool, where: str) -> Axis:
    w = f"{where}: axis {field!r}"
    if not isinstance(field, str) or not field.strip():
        raise ValueError(f"{where}: axis names must be dotted scenario fields, got {field!r}")
    if isinstance(v, list):
        v = {"values": v}
    v = _mapping(v, w)
    check_keys(v, _AXIS_KEYS, f"key(s) of {w}")
    relative = v.get("relative", False)
    if not isinstance(relative, bool):
        raise ValueError(f"{w}: relative must be true or false, got {relative!r}")
    label = str(v.get("label", field))
    kinds = [k for k in ("values", "log", "linear", "range") if k in v]
    if len(kinds) != 1:
        raise ValueError(f"{w}: give exactly one of values, log, linear, range; got {kinds or 'none'}")
    kind = kinds[0]
    if sampled != (kind == "range"):
        need = "range: [low, high]" if sampled else "values, log or linear"
        raise ValueError(f"{w}: this design needs {need}, got {kind}")
    if kind == "range":
        lo, hi = _pair(v["range"], w)
        return Axis(field, (), (lo, hi), False, relative, label)
    if kind == "values":
        values = _list(v["values"], f"{w}: values")
        if "points" in v:
            raise ValueError(f"{w}: points applies to log and linear grids")
        return Axis(field, values, None, False, relative, label)
    lo, hi = _pair(v[kind], w)
    n = _int(v.get("points"), f"{w}: points", 2)
    if kind == "log":
        if lo <= 0:
            raise ValueError(f"{w}: a log grid needs 0 < low, got {lo}")
        values = tuple(float(x) for x in np.geomspace(lo, hi, n))
    else:
        values = tuple(float(x) for x in np.linspace(lo, hi, n))
    return Axis(field, values, None, kind == "log", relative, label)


def _pair(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise ValueError(f"{where}: bounds must be [low, high], got {v!r}")
    lo, hi = (_number(x, f"{where}: bound") for x in v)
    if not lo < hi:
        raise ValueError(f"{where}: bounds must have low < high, got {v!r}")
    return lo, hi


# ---- expansion --------------------------------------------------------------------------------
def _snap(axis: Axis, value: Any, nominal: Mapping[str, Any]) -> Any:
    """A grid value within 1e-9 (relative) of the nominal value becomes the nominal value
    exactly, so that the nominal point is the rig's scenario bit for bit."""
    nom = nominal.get(axis.field)
    if (
        isinstance(value, float)
        and isinstance(nom, (int, float))
        and not isinstance(nom, bool)
        and math.isclose(value, float(nom), rel_tol=1e-9)
    ):
        return float(nom)
    return value


def _expand(sweep: Sweep, spec: StudySpec) -> list[Point]:
    axes = sweep.axes
    if sweep.design == "grid":
        grids = [[_snap(a, v, spec.nominal) for v in a.values] for a in axes]
        combos = [
            (idx, [grids[j][i] for j, i in enumerate(idx)])
            for idx in itertools.product(*(range(len(g)) for g in grids))
        ]
    elif sweep.design == "oat":
        combos = []
        for j, a in enumerate(axes):
            for i, v in enumerate(a.values):
                idx = tuple(i if jj == j else -1 for jj in range(len(axes)))
                combos.append(
                    (idx, [_snap(a, v, spec.nominal) if jj == j else None for jj in range(len(axes))])
                )
    else:
        X = sample_design(sweep)
        combos = [((i,), [float(x) for x in row]) for i, row in enumerate(X)]
    points = []
    for idx, vals in combos:
        values = {a.field: v for a, v in zip(axes, vals) if v is not None}
        points.append(Point(sweep.name, tuple(idx), values, resolve_overrides(spec, axes, values)))
    return points


def sample_design(sweep: Sweep) -> np.ndarray:
    """The (n, D) rows of a sampled design (SALib for morris and sobol)."""
    problem = salib_problem(sweep)
    if sweep.design == "morris":
        from SALib.sample import morris

        return morris.sample(problem, sweep.draws, num_levels=4, seed=sweep.seed)
    if sweep.design == "sobol":
        from SALib.sample import sobol

        return sobol.sample(problem, sweep.draws, calc_second_order=False, seed=sweep.seed)
    rng = np.random.default_rng(sweep.seed)
    lo = np.array([a.bounds[0] for a in sweep.axes])
    hi = np.array([a.bounds[1] for a in sweep.axes])
    return lo + (hi - lo) * rng.random((sweep.draws, len(sweep.axes)))


def salib_problem(sweep: Sweep) -> dict[str, Any]:
    """The SALib problem of a sampled sweep."""
    return {
        "num_vars": len(sweep.axes),
        "names": [a.field for a in sweep.axes],
        "bounds": [list(a.bounds) for a in sweep.axes],
    }


def resolve_overrides(
    spec: StudySpec,
    axes: Sequence[Axis],
    values: Mapping[str, Any],
    base_value: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """The point's dotted Scenario overrides: the study's ``scenario`` then its axis values
    (derived axes expanded; relative values times the base value, resolved by the engine)."""
    out = dict(spec.scenario)
    for a in axes:
        if a.field not in values:
            continue
        v = values[a.field]
        if a.field in DERIVED:
            if a.relative:
                raise ValueError(f"axis {a.field!r} is derived; relative: true is not allowed for it")
            out.update(DERIVED[a.field](v))
        elif a.relative:
            out[a.field] = ("relative", v)
        else:
            out[a.field] = v
    return out
