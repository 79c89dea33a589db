"""``capri study identify``: the study file, its knobs and registers, and the loss.

Which model explains the experiment? The study varies *knobs* (continuous unknowns of the
rig: sensor artefacts, friction, true-versus-belief plant errors, delay) and *registers*
(the discrete choices of the ambiguity registers: trajectory options, controller options),
evaluates the paper's seven controllers with the paper's gains through the batched
evaluator (:meth:`capri_gym.Scenario.lane_inputs`, one compiled ``run_batch`` call per
controller and column), and compares the simulated err1/err2 with Tables 1-2
(:func:`capri_gym.reproduce.summary.paper_view`).

The study file (``configs/studies/identify.yaml``) holds one top-level key ``identify``::

    identify:
      title: ..., question: ...
      controllers: [pd, sli, spb, c1, c2, c3, c4]
      base: {artefacts: paper, artefacts.friction: {}}   # dotted Scenario overrides of the model
      rows: {ideal: {artefacts: ideal}, default: {artefacts: paper}}   # baselines
      seeds: [0]                  # fit seeds; check_seeds: the report's (held-out) seeds
      noise_sets: 8               # seed sets of the loss noise at the best point (threshold)
      fit: {trajectories: [1, 2, 3], trials: 240, restarts: 3, sampler: tpe, seed: 0, batch: 16}
      cv: {trials: 240, loco: true, loto: true}   # leave-one-controller / trajectory-out folds
      loss: {err2: 1.0, err1: 0.25, fail: 1.0, cap_decades: 3.0}
      knobs:  {name: {field, range: [lo, hi], log, step, default, unit, why}}
      registers: {name: {field, values: [...], why}}   # the first value is the default
      target: paper | {synthetic: {knob: value}, seeds: [...], registers: {...}}
      power: {truths: {name: {knobs, registers, draw}}, seeds: [...], scatter: [residual, ...]}
      quick: {...}                 # keys replaced for --quick

A knob's ``field`` is a dotted Scenario field (``artefacts.potentiometer.sigma``), or one of
the derived fields of :data:`DERIVED_KNOBS`: ``tachometers.clip_speed`` (link-side rad/s at
which the tachometer reading clips; sets the ADC range at the tachometer's gain) and
``true.<param>`` (the true plant's parameter as a multiple of the belief's, which stays
nominal). A register's ``field`` is ``trajectory.<option>`` (an option of the built-in
trajectories; applied to those that have it), ``controller.<option>`` (an option of
:class:`capri_gym.controllers.Controller`; applied to the controllers that take it) or a
dotted Scenario field. Every name and range is checked before anything runs; a bad one is a
one-line ``ValueError``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from capri_gym import __version__
from capri_gym.config import check_keys
from capri_gym.controllers import get_controller
from capri_gym.controllers.base import CONTROLLER_NAMES, OPTIONS, option_users
from capri_gym.metrics import FAIL_ERR2
from capri_gym.provenance import to_jsonable
from capri_gym.reproduce.config import load_repro_config
from capri_gym.reproduce.summary import COLUMNS, paper_view
from capri_gym.scenario import Scenario
from capri_gym.sources import code_digest
from capri_gym.trajectories import make_reference
from capri_gym.trajectories.reference import builtin_defaults

__all__ = [
    "Knob",
    "Register",
    "IdentifySpec",
    "parse_identify",
    "is_identify",
    "Evaluator",
    "cell_terms",
    "loss_of",
    "DERIVED_KNOBS",
    "columns_of",
    "View",
]

View = dict[tuple[str, str], dict[str, Any]]
DERIVED_KNOBS = ("tachometers.clip_speed", "true.<param>")
_TOP = (
    "title",
    "question",
    "controllers",
    "base",
    "rows",
    "seeds",
    "check_seeds",
    "fit",
    "cv",
    "loss",
    "knobs",
    "registers",
    "target",
    "ensemble",
    "slices",
    "noise_sets",
    "power",
    "sim",
    "quick",
)
_KNOB_KEYS = ("field", "range", "log", "step", "default", "unit", "why")
_REG_KEYS = ("field", "values", "labels", "why")
_FIT_KEYS = ("trajectories", "trials", "restarts", "sampler", "seed", "batch")
_CV_KEYS = ("trials", "loco", "loto")
_POWER_KEYS = ("truths", "seeds", "scatter")
_TRUTH_KEYS = ("knobs", "registers", "draw")
SCATTER_LEVELS = ("residual", "rounding", "none")
_LOSS_KEYS = ("err2", "err1", "fail", "cap_decades")
_VIEW_METRICS = ("err1", "err2", "chattering2", "ic_peak2", "ic_rms2")


@dataclass(frozen=True)
class Knob:
    """A continuous unknown with its physically argued range.

    Attributes
    ----------
    name
        Short name (figures, tables, Optuna parameter).
    field
        Dotted Scenario field or a :data:`DERIVED_KNOBS` form.
    lo, hi
        Range (the knob's unit).
    log
        Sampled and sliced on a log scale.
    step
        Grid step of the sampler (e.g. the delay on 0.25 ms), ``None`` = continuous.
    default
        The value of the default profile (the fit's first trial).
    unit, why
        Unit and the physical argument for the range.
    """

    name: str
    field: str
    lo: float
    hi: float
    log: bool = False
    step: float | None = None
    default: float = 0.0
    unit: str = ""
    why: str = ""

    def unit_of(self, v: float) -> float:
        """Position of ``v`` in the range, 0..1 (log scale for log knobs)."""
        if self.log:
            return (math.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def grid(self, n: int) -> np.ndarray:
        """``n`` points spanning the range (on the step grid when there is one)."""
        g = np.geomspace(self.lo, self.hi, n) if self.log else np.linspace(self.lo, self.hi, n)
        if self.step:
            g = np.unique(np.round((g - self.lo) / self.step) * self.step + self.lo)
        return g


@dataclass(frozen=True)
class Register:
    """A discrete choice of the ambiguity registers (``values[0]`` is the default)."""

    name: str
    field: str
    values: tuple[Any, ...]
    why: str = ""


@dataclass(frozen=True)
class IdentifySpec:
    """A validated identification study file (see the module docstring)."""

    name: str
    title: str
    question: str
    controllers: tuple[str, ...]
    base: dict[str, Any]
    rows: dict[str, dict[str, Any]]
    seeds: tuple[int, ...]
    check_seeds: tuple[int, ...]
    fit_trajectories: tuple[int, ...]
    trials: int
    restarts: int
    batch_size: int
    sampler: str
    sampler_seed: int
    cv_trials: int
    loco: bool
    loto: bool
    noise_sets: int
    loss: dict[str, float]
    knobs: tuple[Knob, ...]
    registers: tuple[Register, ...]
    target: dict[str, Any]
    ensemble: dict[str, float]
    slice_points: int
    sim: dict[str, Any]
    power: dict[str, Any] = field(default_factory=dict)
    quick: bool = False
    source: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def defaults(self) -> dict[str, float]:
        """Knob -> value of the default profile."""
        return {k.name: k.default for k in self.knobs}

    @property
    def default_registers(self) -> dict[str, Any]:
        """Register -> its default (first) value."""
        return {r.name: r.values[0] for r in self.registers}


def is_identify(data: Mapping[str, Any]) -> bool:
    """Whether a study file's mapping is an identification study (top-level key ``identify``)."""
    return isinstance(data, Mapping) and set(data) == {"identify"}


def columns_of(traj: int) -> tuple[str, ...]:
    """The Tables 1-2 columns of a trajectory: ``1/1``; ``t/t`` and ``t/1`` for t = 2, 3."""
    return tuple(c for c in COLUMNS if c.startswith(f"{traj}/"))


# ---- parsing ----------------------------------------------------------------------------------
def parse_identify(data: Mapping[str, Any], name: str, quick: bool = False) -> IdentifySpec:
    """An :class:`IdentifySpec` from the file's mapping (``quick`` applies its ``quick:`` keys).

    Raises
    ------
    ValueError
        One line naming the bad key or value and what is allowed.
    """
    where = f"study {name!r}"
    if not is_identify(data):
        raise ValueError(f"{where}: an identification study has the one top-level key 'identify'")
    d = dict(data["identify"])
    check_keys(d, _TOP, f"key(s) of {where}")
    raw = dict(d)
    if quick:
        q = d.get("quick") or {}
        check_keys(q, [k for k in _TOP if k != "quick"], f"key(s) of {where} quick")
        d.update(q)
    ctrls = tuple(d.get("controllers", CONTROLLER_NAMES))
    bad = [c for c in ctrls if c not in CONTROLLER_NAMES]
    if bad or not ctrls:
        raise ValueError(f"{where}: unknown controller(s) {bad}; allowed: {', '.join(CONTROLLER_NAMES)}")
    fit = _map(d.get("fit") or {}, f"{where}: fit")
    check_keys(fit, _FIT_KEYS, f"key(s) of {where}: fit")
    trajs = fit.get("trajectories", [1, 2, 3])
    if not isinstance(trajs, list) or not trajs or any(t not in (1, 2, 3) for t in trajs) \
            or len(set(trajs)) != len(trajs):
        raise ValueError(f"{where}: fit.trajectories must list distinct trajectories of 1, 2, 3, "
                         f"got {trajs!r}")
    sampler = fit.get("sampler", "tpe")
    if sampler not in ("tpe", "cma", "random"):
        raise ValueError(f"{where}: fit.sampler={sampler!r}; allowed: tpe, cma, random")
    loss = {"err2": 1.0, "err1": 0.25, "fail": 1.0, "cap_decades": 3.0}
    lraw = _map(d.get("loss") or {}, f"{where}: loss")
    check_keys(lraw, _LOSS_KEYS, f"key(s) of {where}: loss")
    loss.update({k: _num(v, f"{where}: loss.{k}", 0.0) for k, v in lraw.items()})
    knobs = tuple(_knob(k, v, where) for k, v in _map(d.get("knobs") or {}, f"{where}: knobs").items())
    if not knobs:
        raise ValueError(f"{where}: knobs must name at least one knob")
    regs = tuple(
        _register(k, v, where) for k, v in _map(d.get("registers") or {}, f"{where}: registers").items()
    )
    ens = {"tolerance": 0.05, "noise_factor": 2.0}
    ens.update(
        {
            k: float(v)
            for k, v in _map(d.get("ensemble") or {}, f"{where}: ensemble").items()
            if _known(k, ens, f"{where}: ensemble")
        }
    )
    cv = _map(d.get("cv") or {}, f"{where}: cv")
    check_keys(cv, _CV_KEYS, f"key(s) of {where}: cv")
    trials = _int(fit.get("trials", 240), f"{where}: fit.trials", 1)
    spec = IdentifySpec(
        name=name,
        title=str(d.get("title", name)),
        question=str(d.get("question", "")).strip(),
        controllers=ctrls,
        base=dict(_map(d.get("base") or {}, f"{where}: base")),
        rows={
            str(k): dict(_map(v or {}, f"{where}: rows.{k}"))
            for k, v in _map(d.get("rows") or {}, f"{where}: rows").items()
        },
        seeds=_seeds(d.get("seeds", [0, 1, 2]), f"{where}: seeds"),
        check_seeds=_seeds(d.get("check_seeds", [10, 11, 12]), f"{where}: check_seeds"),
        fit_trajectories=tuple(int(t) for t in trajs),
        trials=trials,
        restarts=_int(fit.get("restarts", 3), f"{where}: fit.restarts", 1),
        batch_size=_int(fit.get("batch", 16), f"{where}: fit.batch", 1),
        sampler=str(sampler),
        sampler_seed=_int(fit.get("seed", 0), f"{where}: fit.seed", 0),
        cv_trials=_int(cv.get("trials", trials), f"{where}: cv.trials", 0),
        loco=bool(cv.get("loco", True)),
        loto=bool(cv.get("loto", True)),
        noise_sets=_int(d.get("noise_sets", 8), f"{where}: noise_sets", 2),
        loss=loss,
        knobs=knobs,
        registers=regs,
        target=_target(d.get("target", "paper"), knobs, regs, where),
        ensemble=ens,
        slice_points=_int(d.get("slices", {}).get("points", 9), f"{where}: slices.points", 3),
        sim=dict(_map(d.get("sim") or {}, f"{where}: sim")),
        power=_power(d.get("power") or {}, knobs, regs, where),
        quick=quick,
        source=raw,
    )
    _check_buildable(spec, where)
    return spec


def _known(k: str, allowed: Mapping[str, Any], where: str) -> bool:
    if k not in allowed:
        raise ValueError(f"unknown key {k!r} of {where}; allowed: {', '.join(allowed)}")
    return True


def _map(v: Any, what: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise ValueError(f"{what} must be a mapping, got {v!r}")
    return v


def _num(v: Any, what: str, low: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got {v!r}")
    if low is not None and v < low:
        raise ValueError(f"{what} must be >= {low}, got {v!r}")
    return float(v)


def _int(v: Any, what: str, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{what} must be an integer >= {low}, got {v!r}")
    return v


def _seeds(v: Any, what: str) -> tuple[int, ...]:
    if not isinstance(v, list) or not v or len(set(v)) != len(v):
        raise ValueError(f"{what} must be a non-empty list of distinct integers >= 0, got {v!r}")
    return tuple(_int(s, f"{what} entry", 0) for s in v)


def _knob(name: str, v: Any, where: str) -> Knob:
    w = f"{where}: knob {name!r}"
    v = _map(v, w)
    check_keys(v, _KNOB_KEYS, f"key(s) of {w}")
    fld = v.get("field")
    if not isinstance(fld, str):
        raise ValueError(f"{w}: field must be a dotted scenario field or one of {', '.join(DERIVED_KNOBS)}")
    rng = v.get("range")
    if not isinstance(rng, list) or len(rng) != 2:
        raise ValueError(f"{w}: range must be [low, high], got {rng!r}")
    lo, hi = (_num(x, f"{w}: range") for x in rng)
    if not lo < hi:
        raise ValueError(f"{w}: range must have low < high, got {rng!r}")
    log = bool(v.get("log", False))
    if log and lo <= 0:
        raise ValueError(f"{w}: a log range needs low > 0, got {rng!r}")
    step = v.get("step")
    if step is not None:
        step = _num(step, f"{w}: step", 0.0)
        if step <= 0 or log:
            raise ValueError(f"{w}: step must be > 0 on a linear range, got {step!r}")
    default = _num(v.get("default", lo), f"{w}: default")
    if not lo <= default <= hi:
        raise ValueError(f"{w}: default {default} is outside the range [{lo}, {hi}]")
    return Knob(name, fld, lo, hi, log, step, default, str(v.get("unit", "")), str(v.get("why", "")).strip())


def _register(name: str, v: Any, where: str) -> Register:
    w = f"{where}: register {name!r}"
    v = _map(v, w)
    check_keys(v, _REG_KEYS, f"key(s) of {w}")
    vals = v.get("values")
    if not isinstance(vals, list) or len(vals) < 2:
        raise ValueError(
            f"{w}: values must list at least two choices (the first is the default), got {vals!r}"
        )
    fld = v.get("field")
    head = str(fld).partition(".")[0]
    if not isinstance(fld, str) or (head == "controller" and fld.partition(".")[2] not in OPTIONS):
        raise ValueError(
            f"{w}: field must be trajectory.<option>, controller.<option> (one of "
            f"{', '.join(o for o in OPTIONS if o != 'belief')}) or a dotted scenario field; got {fld!r}"
        )
    return Register(name, fld, tuple(vals), str(v.get("why", "")).strip())


def _target(t: Any, knobs: Sequence[Knob], regs: Sequence[Register], where: str) -> dict[str, Any]:
    if t == "paper":
        return {"kind": "paper"}
    t = _map(t, f"{where}: target")
    check_keys(t, ("synthetic", "seeds", "registers"), f"key(s) of {where}: target")
    names = {k.name for k in knobs}
    truth = dict(_map(t.get("synthetic") or {}, f"{where}: target.synthetic"))
    bad = sorted(set(truth) - names)
    if bad:
        raise ValueError(f"{where}: target.synthetic names unknown knob(s) {bad}; allowed: {sorted(names)}")
    return {
        "kind": "synthetic",
        "truth": truth,
        "seeds": _seeds(t.get("seeds", [100, 101]), f"{where}: target.seeds"),
        "registers": dict(t.get("registers") or {}),
    }


def _power(p: Any, knobs: Sequence[Knob], regs: Sequence[Register], where: str) -> dict[str, Any]:
    """The power test's truths (knob and register values, or a seeded draw from the box),
    target seeds and scatter levels."""
    p = _map(p, f"{where}: power")
    check_keys(p, _POWER_KEYS, f"key(s) of {where}: power")
    if not p:
        return {}
    by_knob, by_reg = {k.name: k for k in knobs}, {r.name: r for r in regs}
    truths = {}
    for name, t in _map(p.get("truths") or {}, f"{where}: power.truths").items():
        w = f"{where}: power truth {name!r}"
        t = _map(t or {}, w)
        check_keys(t, _TRUTH_KEYS, f"key(s) of {w}")
        kv = dict(_map(t.get("knobs") or {}, f"{w}: knobs"))
        for k, v in kv.items():
            if k not in by_knob:
                raise ValueError(f"{w}: unknown knob {k!r}; allowed: {', '.join(by_knob)}")
            kb = by_knob[k]
            if not kb.lo <= _num(v, f"{w}: knobs.{k}") <= kb.hi:
                raise ValueError(f"{w}: knobs.{k} = {v} is outside its range [{kb.lo:g}, {kb.hi:g}]")
        rv = dict(_map(t.get("registers") or {}, f"{w}: registers"))
        for r, v in rv.items():
            if r not in by_reg or v not in by_reg[r].values:
                allowed = list(by_reg[r].values) if r in by_reg else list(by_reg)
                raise ValueError(f"{w}: register {r} = {v!r}; allowed: {allowed}")
        draw = t.get("draw")
        truths[str(name)] = {"knobs": kv, "registers": rv,
                             "draw": None if draw is None else _int(draw, f"{w}: draw", 0)}
    if len(truths) < 1:
        raise ValueError(f"{where}: power.truths must name at least one truth")
    scatter = list(p.get("scatter", ["residual"]))
    bad = [s for s in scatter if s not in SCATTER_LEVELS]
    if bad or not scatter:
        raise ValueError(f"{where}: power.scatter {bad or scatter}; allowed: {', '.join(SCATTER_LEVELS)}")
    return {"truths": truths, "seeds": _seeds(p.get("seeds", [100, 101]), f"{where}: power.seeds"),
            "scatter": scatter}


def _check_buildable(spec: IdentifySpec, where: str) -> None:
    """Build the scenario at both ends of every knob and at every register value."""
    ev = Evaluator(spec, None)
    for k in spec.knobs:
        for v in (k.lo, k.hi):
            try:
                ev.scenario({k.name: v}, spec.default_registers, spec.fit_trajectories[0])
            except ValueError as exc:
                raise ValueError(f"{where}: knob {k.name!r} = {v}: {exc}") from None
    for r in spec.registers:
        for v in r.values:
            regs = dict(spec.default_registers, **{r.name: v})
            try:
                for t in (1, 2, 3):
                    ev.scenario(spec.defaults, regs, t)
                    for c in spec.controllers:
                        get_controller(c, **ev.controller_options(regs, c))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"{where}: register {r.name!r} = {v!r}: {exc}") from None


# ---- evaluation -------------------------------------------------------------------------------
class Evaluator:
    """Evaluate the paper's controllers with the paper's gains at a point of the model.

    Every evaluation goes through :meth:`Scenario.lane_inputs` and one compiled
    ``run_batch`` call per controller (the studies' and the tuner's code path), and is
    cached by the hash of the resolved scenario, the controller options, the gains column
    and the seeds (in memory and in ``<cache>/evals.jsonl``).
    """

    def __init__(self, spec: IdentifySpec, cache: Path | None) -> None:
        self.spec = spec
        self.cache = cache
        self.memo: dict[str, dict[str, Any]] = {}
        self._scenarios: dict[str, tuple[Scenario, dict[str, Any]]] = {}
        self.computed = 0
        self.fail_fraction = load_repro_config().fail_fraction
        if cache is not None and (cache / "evals.jsonl").is_file():
            for line in (cache / "evals.jsonl").read_text().splitlines():
                try:
                    rec = json.loads(line)
                    self.memo[rec["key"]] = rec["value"]
                except (ValueError, KeyError):
                    continue

    # ---- the model at a point ----
    def overrides(self, knobs: Mapping[str, float], base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Dotted Scenario overrides of the model: ``base`` (default the study's) then the knobs."""
        out = copy.deepcopy(dict(self.spec.base if base is None else base))  # the profile code may fill them
        ref = Scenario().replace(**copy.deepcopy(out))
        true_params: dict[str, float] = {}
        for k in self.spec.knobs:
            if k.name not in knobs:
                continue
            v = float(knobs[k.name])
            if k.field == "tachometers.clip_speed":
                t = ref.artefacts.tachometers
                out["artefacts.tachometers.range_v"] = v * t.gain(ref.plant.N)
            elif k.field.startswith("true."):
                true_params[k.field[5:]] = v
            else:
                out[k.field] = v
        if true_params:
            plant = ref.plant
            bad = [p for p in true_params if not hasattr(plant, p) or p == "variant_name"]
            if bad:
                raise ValueError(
                    f"unknown plant parameter true.{bad[0]}; allowed: true.<a PlantParams field>"
                )
            out["belief"] = plant
            for p, f in true_params.items():
                out[f"plant.{p}"] = f * float(getattr(plant, p))
        return out

    def scenario(
        self,
        knobs: Mapping[str, float],
        regs: Mapping[str, Any],
        traj: int,
        base: Mapping[str, Any] | None = None,
    ) -> Scenario:
        """The scenario of the model on trajectory ``traj`` (knobs and registers applied)."""
        base = dict(self.spec.base if base is None else base)
        topts = builtin_defaults(traj)
        chosen = {}
        for r in self.spec.registers:
            head, _, opt = r.field.partition(".")
            if head == "trajectory" and opt in topts and r.name in regs:
                chosen[opt] = regs[r.name]
            elif head not in ("trajectory", "controller") and r.name in regs:
                base[r.field] = regs[r.name]  # before the knobs: a plant variant is also the belief
        ov = self.overrides(knobs, base)
        ov["trajectory"] = make_reference(traj, **chosen) if chosen else traj
        sim = {f"sim.{k}": v for k, v in self.spec.sim.items()}
        s = Scenario().replace(**copy.deepcopy(ov))
        return s.replace(**sim) if sim else s

    def controller_options(self, regs: Mapping[str, Any], controller: str) -> dict[str, Any]:
        """The controller options of the registers that apply to ``controller``."""
        out = {}
        for r in self.spec.registers:
            head, _, opt = r.field.partition(".")
            if head == "controller" and r.name in regs and controller in option_users().get(opt, ()):
                out[opt] = regs[r.name]
        return out

    def touches(self, reg: Register, traj: int) -> bool:
        """Whether a register can change the cells of trajectory ``traj``."""
        head, _, opt = reg.field.partition(".")
        if head == "trajectory":
            return opt in builtin_defaults(traj)
        if head == "controller":
            return any(c in option_users().get(opt, ()) for c in self.spec.controllers)
        return True

    # ---- cells ----
    def view(
        self,
        knobs: Mapping[str, float],
        regs: Mapping[str, Any],
        columns: Sequence[str],
        seeds: Sequence[int] | None = None,
        base: Mapping[str, Any] | None = None,
        controllers: Sequence[str] | None = None,
    ) -> View:
        """Simulated cells ``(controller, column) -> {failed, n, n_failed, err1, err2, ...}``."""
        out: View = {}
        seeds = tuple(self.spec.seeds if seeds is None else seeds)
        for col in columns:
            traj, gains = (int(x) for x in col.split("/"))
            s, desc = self._scenario(knobs, regs, traj, base)
            rnd = any(s.artefacts.random_stages) or s.artefacts.mismatch is not None
            use = seeds if rnd else (0,)
            for c in controllers or self.spec.controllers:
                g = "paper" if gains == traj else f"paper:{gains}"
                out[(c, col)] = self._cell(s, desc, c, regs, g, use)
        return out

    def batch_views(
        self,
        points: Sequence[tuple[Mapping[str, float], Mapping[str, Any]]],
        cells: Sequence[tuple[str, str]],
        seeds: Sequence[int] | None = None,
    ) -> list[View]:
        """The cells ``(controller, column)`` of every point ``(knobs, registers)``, one view per
        point, from as few compiled calls as there are distinct (controller, options,
        trajectory, sampling, current limits): the points' lanes (their own plant, belief and
        artefact arrays, seeds x points x gain columns) go through one ``run_batch`` call each.

        A lane's result does not depend on the batch it runs in (the scalar core runs each lane
        on its own), so a cell here equals :meth:`view`'s bit for bit; these cells are not
        written to the evaluation cache (the fit's trials are stored in its study).
        """
        from capri_gym.metrics import compute_metrics
        from capri_gym.sim.cores import run_lanes

        seeds = tuple(self.spec.seeds if seeds is None else seeds)
        groups: dict[tuple, dict[str, Any]] = {}
        for p, (knobs, regs) in enumerate(points):
            for c, col in cells:
                traj, gcol = (int(x) for x in col.split("/"))
                s, _ = self._scenario(knobs, regs, traj, None)
                rnd = any(s.artefacts.random_stages) or s.artefacts.mismatch is not None
                use = np.asarray(seeds if rnd else (0,), dtype=np.int64)
                ctrl = s.controller(c, **self.controller_options(regs, c))
                gains = "paper" if gcol == traj else f"paper:{gcol}"
                li = s.lane_inputs(ctrl, gains, use, check_bounds=False)
                ref = s.samples
                key = (ctrl.cid, li.options.tobytes(), id(ref), li.sim, s.current_limits, s.metric_window,
                       np.asarray(li.x0).tobytes())
                g = groups.setdefault(key, {"ref": ref, "li": li, "rows": [], "G": [], "P": [], "Pb": [],
                                            "A": [], "seeds": []})
                n = len(use)
                g["rows"].append((p, c, col, n))
                g["G"].append(li.gains_si)
                g["P"].append(li.plants)
                g["Pb"].append(np.broadcast_to(li.beliefs, (n, li.beliefs.shape[-1])))
                g["A"].append(np.broadcast_to(li.artefacts, (n, li.artefacts.shape[-1])))
                g["seeds"].append(use)
        def run(item: tuple[tuple, dict[str, Any]]) -> dict[str, np.ndarray]:
            (cid, _, _, sim, limits, window, _), g = item
            li = g["li"]
            res = run_lanes(cid, np.vstack(g["G"]), li.options, np.vstack(g["P"]), np.vstack(g["Pb"]),
                            np.vstack(g["A"]), g["ref"], li.x0, np.concatenate(g["seeds"]), sim)
            return compute_metrics(res.err, res.cmd, res.status, res.t_end, sim.Ts, window, i_max=limits)

        # Most groups hold one lane (a point's registers make its own group), which run_batch
        # runs on one thread: the groups themselves run side by side (the kernels release the GIL).
        with ThreadPoolExecutor(max_workers=max(1, numba.get_num_threads())) as pool:
            metrics = list(pool.map(run, groups.items()))
        out: list[View] = [{} for _ in points]
        for g, m in zip(groups.values(), metrics):
            i = 0
            for p, c, col, n in g["rows"]:
                out[p][(c, col)] = _summary({k: v[i:i + n] for k, v in m.items()}, self.fail_fraction)
                i += n
            self.computed += len(g["rows"])
        return out

    def _scenario(
        self, knobs: Mapping[str, float], regs: Mapping[str, Any], traj: int, base: Mapping[str, Any] | None
    ) -> tuple[Scenario, dict[str, Any]]:
        """The scenario and its description, memoised (the register product repeats them)."""
        scen_regs = {
            r.name: regs.get(r.name) for r in self.spec.registers if not r.field.startswith("controller.")
        }
        key = _digest({"k": dict(knobs), "r": scen_regs, "t": traj, "b": base})
        hit = self._scenarios.pop(key, None)
        if hit is None:
            s = self.scenario(knobs, regs, traj, base)
            hit = (s, s.describe())
        self._scenarios[key] = hit  # most recent last
        while len(self._scenarios) > 64:
            self._scenarios.pop(next(iter(self._scenarios)))
        return hit

    def _cell(
        self,
        s: Scenario,
        desc: dict[str, Any],
        c: str,
        regs: Mapping[str, Any],
        gains: str,
        seeds: Sequence[int],
    ) -> dict[str, Any]:
        opts = self.controller_options(regs, c)
        key = _digest(
            {
                "v": __version__,
                "code": code_digest(("tuning.experiments.identify.study",)),
                "scenario": desc,
                "controller": c,
                "options": opts,
                "gains": gains,
                "seeds": list(seeds),
            }
        )
        if key in self.memo:
            return self.memo[key]
        ctrl = s.controller(c, **opts)
        res = s.lane_inputs(ctrl, gains, np.asarray(seeds, dtype=np.int64), check_bounds=False).run()
        m = s.metrics(res.err, res.cmd, res.status, res.t_end)
        value = _summary(m, self.fail_fraction)
        self.memo[key] = value
        self.computed += 1
        if self.cache is not None:
            self.cache.mkdir(parents=True, exist_ok=True)
            with (self.cache / "evals.jsonl").open("a") as fh:
                fh.write(json.dumps({"key": key, "value": to_jsonable(value)}) + "\n")
        return value


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(to_jsonable(obj), sort_keys=True, default=str).encode()).hexdigest()


def _summary(m: Mapping[str, np.ndarray], fail_fraction: float) -> dict[str, Any]:
    """Seed statistics of one cell: means over the seeds that did not fail."""
    bad = np.asarray(m["failed"], dtype=bool)
    n, nf = int(bad.size), int(bad.sum())
    failed = nf >= fail_fraction * n
    row: dict[str, Any] = {"failed": bool(failed), "n": n, "n_failed": nf}
    for k in _VIEW_METRICS:
        v = np.asarray(m[k], dtype=float)[~bad]
        row[k] = None if failed or not v.size else float(v.mean())
    return row


# ---- the loss -----------------------------------------------------------------------------------
def paper_target() -> View:
    """Tables 1-2 as a view (``failed`` where the paper prints x)."""
    return paper_view(load_repro_config())


def target_view(spec: IdentifySpec, ev: Evaluator) -> View:
    """The cells the study fits and validates against: Tables 1-2, or a synthetic target."""
    if spec.target["kind"] == "paper":
        return paper_view(load_repro_config())
    knobs = dict(spec.defaults, **spec.target["truth"])
    regs = dict(spec.default_registers, **spec.target["registers"])
    cols = [c for t in (1, 2, 3) for c in columns_of(t)]
    return ev.view(knobs, regs, cols, spec.target["seeds"])


def cell_terms(
    sim: View, target: View, columns: Sequence[str], loss: Mapping[str, float], controllers: Sequence[str]
) -> list[dict[str, Any]]:
    """One term per compared cell and metric: the clipped log10 ratio simulated / target.

    A finite target cell compares err2 (weight ``loss.err2``) and err1 (``loss.err1``); a
    simulated failure there counts as ``cap_decades``. A target cell printed as failed
    (``x``) must fail: one term of weight ``loss.fail``, 0 when it fails, ``cap_decades``
    when it runs. Cells the target does not print are skipped.
    """
    cap = loss["cap_decades"]
    out = []
    for c in controllers:
        for col in columns:
            t, s = target.get((c, col)), sim.get((c, col))
            if t is None or s is None:
                continue
            if t["failed"]:
                r = 0.0 if s["failed"] else cap
                out.append(
                    {
                        "controller": c,
                        "column": col,
                        "metric": "fails",
                        "target": None,
                        "sim": None if s["failed"] else s["err2"],
                        "r": r,
                        "w": loss["fail"],
                    }
                )
                continue
            for metric in ("err2", "err1"):
                tv = t.get(metric)
                if tv is None or tv <= 0:
                    continue
                sv = None if s["failed"] else s.get(metric)
                r = cap if sv is None or not sv > 0 else float(np.clip(np.log10(sv / tv), -cap, cap))
                out.append(
                    {
                        "controller": c,
                        "column": col,
                        "metric": metric,
                        "target": tv,
                        "sim": sv,
                        "r": r,
                        "w": loss[metric],
                    }
                )
    return out


def loss_of(terms: Sequence[Mapping[str, Any]]) -> float:
    """Weighted mean of the squared terms (decades^2); nan without terms."""
    w = sum(t["w"] for t in terms)
    return float(sum(t["w"] * t["r"] ** 2 for t in terms) / w) if w > 0 else float("nan")


def fail_value() -> float:
    """err2 (paper units) above which a run counts as failed."""
    return FAIL_ERR2
