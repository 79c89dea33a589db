"""The report of ``capri study identify``: README, figures, data files, the fitted profile.

The report folder (default ``results/studies/identify/``, ``identify-quick`` with ``--quick``):

==========================  ================================================================
``README.md``               the answer (first paragraph), method, power test, the joint fit's
                            knobs and registers, folds, cells, scorecard, Remark 4, verdict
``results.json``            every number of the report and the study file as run
``cells.csv``               every cell: paper, ideal, default, fitted (report seeds)
``trials.csv``              every trial of the joint fit (restart, knobs, registers, loss)
``slices.csv``              the one-coordinate slices through every restart's best
``folds.csv``               each fold: held-out loss, trivial predictor, fitted knobs
``power.csv``               each power run: truth, scatter, recovery, held-out wins
``joint_fit_profile.yaml``  the fitted artefacts as a named profile (``--artefacts FILE``)
``joint_fit.json``          the fitted point (knobs, registers, dotted overrides), provenance
``provenance.json``         package version, git commit, libraries, seeds, the command line
``figures/*.png``           slices; predicted against paper cells; the power test
``study.db``                the Optuna studies (SQLite; resumed by a rerun)
==========================  ================================================================

``fitted_profile.yaml`` and ``fitted.json`` in the same folder are the trajectory-1 fit of the
earlier method (commit 40df944), kept unchanged because the studies of results/studies/ use it
as one of their rig models; this report does not write them.
"""

from __future__ import annotations

import csv
import math
import shlex
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from capri_gym.provenance import provenance, write_json
from capri_gym.reproduce.findings import LABEL
from capri_gym.reproduce.tables import markdown_table
from tuning.experiments.identify.pipeline import identify
from tuning.experiments.identify.study import Evaluator, IdentifySpec, parse_identify
from tuning.experiments.studies.cells import log_run, run_log

__all__ = ["run_identify", "IdentifyRun", "write_report", "answer", "verdict_text"]

ROW_LABEL = {"ideal": "ideal sensors", "default": "default profile (paper)", "fitted": "joint fit"}
REMARK4_CLIP = 6.981
"""Remark 4's tachometer clipping level, link side (rad/s): 6 V/krpm into +-10 V at 1:25."""
TRAJ1_PEAK_SPEED = 7.2
"""Trajectory 1's peak link speed (rad/s), the study file's argument for the clip range."""


class IdentifyRun:
    """What an identification run produced (``spec``, ``out``, ``result``, ``stats``)."""

    def __init__(self, spec: IdentifySpec, out: Path, result: dict[str, Any], wall_s: float) -> None:
        self.spec, self.out, self.result = spec, out, result
        self.stats = _Stats(result["evaluations"], wall_s)


class _Stats:
    def __init__(self, computed: int, wall_s: float) -> None:
        self.total, self.computed, self.cached, self.wall_s = computed, computed, 0, wall_s


def run_identify(
    data: Mapping[str, Any], name: str, quick: bool, out: Path, progress: bool, command: Sequence[str]
) -> IdentifyRun:
    """Validate the study file, run the identification, write the report."""
    spec = parse_identify(data, name, quick)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = identify(spec, out, progress)
    wall = time.perf_counter() - t0
    log_run(out / ".cache", evaluations=res["evaluations"], wall_s=round(wall, 1))
    write_report(spec, res, out, list(command), wall)
    return IdentifyRun(spec, out, res, wall)


def _wall(out: Path, wall_s: float, evaluations: int, host: str) -> str:
    runs = [r for r in run_log(out / ".cache") if r.get("evaluations")]
    text = f"Wall time on this machine ({host}, 2 CPUs shared with other jobs): "
    if runs:
        total = sum(r["wall_s"] for r in runs)
        n = sum(r["evaluations"] for r in runs)
        text += f"{total:.0f} s ({total / 60:.1f} min) for {n} cell evaluations. "
    return (
        text + f"This report was written by an invocation of {wall_s:.0f} s ({evaluations} cell evaluations)."
    )


# ---- numbers to text ----------------------------------------------------------------------------
def _f(x: Any, d: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{d}g}"


def _cell(failed: Any, v: Any) -> str:
    return "x" if failed else _f(v)


def _knob_text(v: Mapping[str, Any]) -> str:
    return v["knob"] if v["verdict"] == "not identifiable" else f"{v['knob']} {v['text']}"


def _loco(r: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [f for f in r["folds"] if f["fold"].startswith("without ") and "trajectory" not in f["fold"]]


def _loto(r: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [f for f in r["folds"] if "trajectory" in f["fold"]]


def _wins(folds: Sequence[Mapping[str, Any]]) -> int:
    return sum(f["heldout"]["fitted"] < f["heldout"]["trivial"] for f in folds)


def _mean(xs: Sequence[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def _short_searches(r: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The power runs whose search ended above the truth's own loss (negative gap): there the
    search, not the tables, set the result."""
    return [x for x in (r.get("power") or {}).get("rows", []) if x["gap"] < 0]


def _misspecification(r: Mapping[str, Any]) -> str:
    """What the folds' spread says, given whether the joint fit's restarts agree."""
    mis = [s["knob"] for s in r["fold_spread"] if s["outside"]]
    if not mis:
        return "Every fold's fitted knobs lie inside the joint fit's accepted intervals."
    knobs = [k for k in r["space"]["knobs"] if k in r["fit"]["agree"]]
    split = [k for k in knobs if not r["fit"]["agree"][k]]
    text = f"The folds fit values outside the joint fit's accepted interval for {', '.join(mis)}. "
    if split or _short_searches(r):
        return text + (
            f"The joint fit's own restarts disagree on {len(split)} of {len(knobs)} knobs"
            + (f" ({', '.join(split)})" if split else "")
            + f" and {len(_short_searches(r))} of {len(r['power']['rows']) if r.get('power') else 0} power "
            "runs ended above their truth's loss, so this spread cannot be told apart from the search's own: "
            "no misspecification verdict at this budget."
        )
    return (
        text + "The restarts agree, so different subsets of the tables want different plants: misspecified."
    )


def _sigma(r: Mapping[str, Any], level: str) -> str:
    return f" (sd {_f(r['power']['sigma_residual'], 2)} decades)" if level == "residual" else ""


def answer(spec: IdentifySpec, r: Mapping[str, Any]) -> str:
    """The first paragraph: the power test, the joint fit against the trivial predictor, knobs."""
    fit = r["fit"]
    loco, loto = _loco(r), _loto(r)
    parts = []
    p = r.get("power")
    if p:
        parts.append(
            f"Power test ({p['summary'][0]['truths']} synthetic truths through the whole pipeline): "
            + "; ".join(
                f"with scatter `{s['level']}`{_sigma(r, s['level'])} every knob and register is recovered "
                f"in {s['recovered_all']} of {s['truths']} truths ({100 * s['knobs_recovered']:.0f} % of "
                f"knobs, {100 * s['registers_recovered']:.0f} % of registers within their stated intervals) "
                f"and the fit beats the trivial predictor on {s['heldout_wins']} of {s['heldout_folds']} "
                "held-out trajectories"
                for s in p["summary"]
            )
            + "."
        )
    parts.append(
        f"Fitted jointly on {len(r['cells'])} cells of all three trajectories ({spec.restarts} restarts x "
        f"{spec.trials} trials), the best loss is {_f(fit['best']['loss'])} decades^2 (restarts: "
        + ", ".join(_f(b["loss"]) for b in fit["restart_bests"])
        + f"; default profile {_f(r['rows']['default']['loss'])}, ideal sensors "
        f"{_f(r['rows']['ideal']['loss'])})."
    )
    if loco:
        fm, tm = _mean([f["heldout"]["fitted"] for f in loco]), _mean([f["heldout"]["trivial"] for f in loco])
        parts.append(
            f"Leaving one controller out, the fit predicts the held-out controller better than the trivial "
            f"predictor in **{_wins(loco)} of {len(loco)}** folds (mean held-out loss {_f(fm)} against "
            f"{_f(tm)})."
        )
    if loto:
        parts.append(
            f"Leaving one trajectory out: **{_wins(loto)} of {len(loto)}** ("
            + "; ".join(
                f"{f['fold']}: {_f(f['heldout']['fitted'])} against {_f(f['heldout']['trivial'])}"
                for f in loto
            )
            + ")."
        )
    by: dict[str, list[str]] = {}
    for v in fit["verdicts"]["knobs"]:
        by.setdefault(v["verdict"], []).append(_knob_text(v))
    parts.append(
        f"Knobs (threshold {_f(fit['threshold'])}): identified: "
        f"{', '.join(by.get('identified', [])) or 'none'}; "
        f"bounded on one side: {', '.join(by.get('upper bound', []) + by.get('lower bound', [])) or 'none'}; "
        f"not identifiable: {', '.join(by.get('not identifiable', [])) or 'none'}."
    )
    return " ".join(parts)


def verdict_text(spec: IdentifySpec, r: Mapping[str, Any]) -> str:
    """The one verdict the report ends with: which rig models the tables support, at which power."""
    fit = r["fit"]
    loco, loto = _loco(r), _loto(r)
    held = [*loco, *loto]
    wins = _wins(held)
    predicts = bool(held) and wins > len(held) / 2
    agree = [k for k, ok in fit["agree"].items() if ok]
    ident = [
        v for v in fit["verdicts"]["knobs"] if v["verdict"] == "identified" and fit["agree"].get(v["knob"])
    ]
    regs = [
        v
        for v in fit["verdicts"]["registers"]
        if v["verdict"] == "identified" and fit["agree"].get(v["register"])
    ]
    p = r.get("power")
    power = (
        "no power test was run"
        if not p
        else "; ".join(
            f"scatter `{s['level']}`: a known truth recovered completely in {s['recovered_all']} of "
            f"{s['truths']} synthetic runs, held-out trajectories predicted better than the trivial "
            f"predictor in {s['heldout_wins']} of {s['heldout_folds']}"
            for s in p["summary"]
        )
    )
    text = (
        f"**Verdict.** At this power ({power}), the paper's tables "
        + ("support" if predicts else "do not support")
        + f" a rig model that predicts held-out cells: the joint fit beats the trivial predictor in {wins} "
        "of "
        f"{len(held)} folds. What the tables do pin down, in every restart: "
        + (", ".join(_knob_text(v) for v in ident) or "no knob")
        + ("; registers " + ", ".join(f"{v['register']} = {v['accepted'][0]}" for v in regs) if regs else "")
        + f" ({len(agree)} of {len(fit['agree'])} knob and register verdicts agree across the "
        f"{spec.restarts} "
        "restarts"
        + (f"; {sum(fit['agree_basin'].values())} across the {len(fit['basin_restarts'])} restarts that "
           "found the best basin" if len(fit.get("basin_restarts", [])) >= 2 else "")
        + "). "
    )
    short = _short_searches(r)
    if short:
        n = len(r["power"]["rows"])
        text += (
            f"In {len(short)} of {n} power runs the search (one restart of {spec.trials} trials) ended above "
            f"the truth's own loss: at this budget the search over {len(r['space']['knobs'])} knobs and "
            f"{len(r['space']['registers'])} registers does not converge, and it, not the tables, limits "
            "the power"
            + ("; the budget needs convergence curves (`python -m tuning.experiments.identify.convergence`) "
               "before these verdicts can be final. " if not (r.get("budget") or {}).get("converged") else
               ", although the joint fit's restarts met the convergence rule: a single restart does not "
               "find every truth's basin. ")
        )
    text += _misspecification(r)
    return text


SAMPLER_NAMES = {"tpe": "Optuna's TPE", "cma": "the engine's CMA-ES", "random": "random search"}


def budget_text(spec: IdentifySpec, b: Mapping[str, Any] | None) -> str:
    """Where the budget comes from: the convergence curves' rule, or that it was not measured."""
    if not b:
        return ("**Budget.** Not measured: no convergence curves (`python -m "
                "tuning.experiments.identify.convergence`) beside this report.")
    runs = "; ".join(
        f"{SAMPLER_NAMES.get(s, s)}, {x['restarts']} x {x['trials']}: "
        + (f"converged at {x['budget']}" if x["budget"] else "not converged")
        + f" (median best at the end {_f(x['median_end'])})"
        for s, x in b["runs"].items())
    rule = (f"**Budget.** From the convergence curves of this search (`convergence/README.md`; the tuner's "
            f"rule: doubling the trials lowers the median best by less than {100 * b['gain']:g} %): {runs}. ")
    if b["follows"]:
        return rule + (f"The study uses the favoured sampler at the rule's budget ({spec.trials} trials)."
                       if b["converged"] else
                       f"The favoured sampler never met the rule: the study uses the curves' length "
                       f"({spec.trials} trials), short of convergence.")
    return rule + (f"**The study file does not follow them**: it runs {spec.sampler} with {spec.trials} "
                   f"trials against the curves' {b['sampler']} with {b['budget']}.")


def remark4_text(r: Mapping[str, Any]) -> str:
    """What the clipping verdict means for Remark 4's tachometer scaling."""
    clip = next((v for v in r["fit"]["verdicts"]["knobs"] if v["knob"] == "clip"), None)
    if clip is None:
        return ""
    lo, hi = clip["interval"]
    default = {(x["controller"], x["column"]): x for x in r["views"].get("default", [])}
    c1 = default.get(("c1", "1/1"))
    c1_text = (
        "C1 fails on trajectory 1 under the default profile (which clips at Remark 4's level), "
        "while the paper runs it on all three trajectories"
        if c1 and c1["failed"]
        else f"C1 on trajectory 1 under the default profile: err2 {_f(c1 and c1.get('err2'))}"
    )
    if lo > REMARK4_CLIP:
        return (
            f"The accepted clipping levels are {clip['text']} rad/s (link side), all above Remark 4's "
            f"{REMARK4_CLIP} rad/s (6 V/krpm into +-10 V at 1:25): the tables are incompatible with the "
            f"tachometers clipping where Remark 4's scaling puts them. {c1_text}. "
            + (
                f"The bound sits above trajectory 1's peak link speed ({TRAJ1_PEAK_SPEED} rad/s): on the "
                "accepted models the tachometers do not clip on trajectory 1 at all."
                if lo > TRAJ1_PEAK_SPEED
                else ""
            )
        )
    return (
        f"The accepted clipping levels ({clip['text']} rad/s) include Remark 4's {REMARK4_CLIP} rad/s: "
        f"the tables do not rule its scaling out. {c1_text}."
    )


# ---- figures ------------------------------------------------------------------------------------
def _figures(spec: IdentifySpec, r: Mapping[str, Any], figures: Path) -> list[Path]:
    from tuning.report import pyplot

    plt = pyplot()
    import matplotlib.ticker

    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("*.png"):
        old.unlink()
    paths = []
    fit = r["fit"]
    knobs = {k.name: k for k in spec.knobs}
    regs = {x.name: x for x in spec.registers}
    names = [*[n for n in r["space"]["knobs"]], *[n for n in r["space"]["registers"]]]
    cols = 4
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(14, 2.6 * rows), squeeze=False)
    verdicts = {v["knob"]: v for v in fit["verdicts"]["knobs"]}
    rverdicts = {v["register"]: v for v in fit["verdicts"]["registers"]}
    for ax, name in zip(axes.flat, names):
        for rr in range(len(fit["restart_bests"])):
            pts = sorted(
                (s["value"], s["loss"]) for s in fit["slices"] if s["name"] == name and s["restart"] == rr
            )
            if pts:
                ax.plot(
                    [p[0] for p in pts],
                    [min(p[1], 10.0) for p in pts],
                    "o-",
                    ms=3,
                    lw=1,
                    color=f"C{rr}",
                    label=f"restart {rr}",
                )
        ax.axhline(fit["threshold"], color="0.5", ls="--", lw=1)
        if name in knobs:
            k = knobs[name]
            lo, hi = verdicts[name]["interval"]
            ax.axvspan(lo, hi, color="C2", alpha=0.15)
            if k.log:
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel(f"{name} ({k.unit})", fontsize=8)
            ax.set_title(f"{name}: {verdicts[name]['verdict']}", fontsize=8)
        else:
            vals = regs[name].values
            ax.set_xticks(range(len(vals)))
            ax.set_xticklabels([str(v) for v in vals], fontsize=6, rotation=20)
            ax.set_title(f"{name}: {rverdicts[name]['verdict']}", fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("loss (decades^2)", fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle(
        "Loss through each restart's best point, one coordinate at a time "
        "(dashed: threshold; band: accepted; capped at 10)"
    )
    fig.tight_layout()
    paths.append(_save(fig, figures / "loss_slices.png"))
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    paper = {(x["controller"], x["column"]): x for x in r["target_view"]}
    fitted = {(x["controller"], x["column"]): x for x in r["views"]["fitted"]}
    held = {}
    for f in _loco(r):
        for x in f["view"]:
            held[(x["controller"], x["column"])] = x
    for ax, metric in zip(axes, ("err2", "err1")):
        top = 1e4 if metric == "err2" else 1e2
        for key, p in paper.items():
            if p["failed"] or p.get(metric) is None:
                continue
            for view, color, marker in ((fitted, "C0", "o"), (held, "C1", "s")):
                s = view.get(key)
                if s is None:
                    continue
                y = top if s["failed"] or s.get(metric) is None else s[metric]
                ax.plot(p[metric], y, marker if not s["failed"] else "v", color=color, ms=5, alpha=0.8)
            ax.annotate(
                f"{LABEL[key[0]]} {key[1]}",
                (p[metric], fitted.get(key, {}).get(metric) or top),
                fontsize=6,
                alpha=0.7,
            )
        lims = [1e-3, top]
        ax.plot(lims, lims, color="0.7", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"paper {metric} (1e-4 rad^2 s)")
        ax.set_ylabel(f"predicted {metric} (1e-4 rad^2 s)")
        ax.plot([], [], "o", color="C0", label="joint fit (every cell fitted)")
        ax.plot([], [], "s", color="C1", label="controller held out (its fold's fit)")
        ax.plot([], [], "v", color="0.4", label="failed (drawn at the top)")
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Predicted against the paper's cells (report seeds)")
    fig.tight_layout()
    paths.append(_save(fig, figures / "predicted_vs_paper.png"))
    plt.close(fig)

    if r.get("power"):
        rows_ = r["power"]["rows"]
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
        labels = [f"{x['truth']} ({x['level']})" for x in rows_]
        kn = [100 * x["recovery"]["knobs_rate"] for x in rows_]
        rg = [100 * (x["recovery"]["registers_rate"] or 0) for x in rows_]
        ix = range(len(rows_))
        axes[0].bar([i - 0.2 for i in ix], kn, 0.4, label="knobs")
        axes[0].bar([i + 0.2 for i in ix], rg, 0.4, label="registers")
        axes[0].set_xticks(list(ix))
        axes[0].set_xticklabels(labels, fontsize=7, rotation=15)
        axes[0].set_ylabel("truth within the stated interval (%)")
        axes[0].set_ylim(0, 105)
        axes[0].legend(fontsize=7)
        for i, x in enumerate(rows_):
            for j, f in enumerate(x["folds"]):
                axes[1].plot(i + 0.1 * (j - 1), f["heldout"]["fitted"], "o", color="C0")
                axes[1].plot(i + 0.1 * (j - 1), f["heldout"]["trivial"], "x", color="C3")
        axes[1].plot([], [], "o", color="C0", label="fitted model")
        axes[1].plot([], [], "x", color="C3", label="trivial predictor")
        axes[1].set_yscale("log")
        axes[1].set_xticks(list(ix))
        axes[1].set_xticklabels(labels, fontsize=7, rotation=15)
        axes[1].set_ylabel("held-out loss, one point per trajectory (decades^2)")
        axes[1].legend(fontsize=7)
        fig.suptitle("Power test: recovery of known truths and held-out prediction")
        fig.tight_layout()
        paths.append(_save(fig, figures / "power.png"))
        plt.close(fig)
    return paths


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=90)
    return path


# ---- files ------------------------------------------------------------------------------------
def _csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    if not rows:
        path.write_text("")
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


def fitted_profile(
    spec: IdentifySpec, knobs: Mapping[str, float], regs: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The fitted artefacts as a profile mapping, and the fitted scenario's dotted overrides
    (the registers that are scenario fields included; trajectory and controller registers are
    options of those, listed in ``joint_fit.json``)."""
    base = dict(spec.base)
    for reg in spec.registers:
        head = reg.field.partition(".")[0]
        if head not in ("trajectory", "controller") and reg.name in regs:
            base[reg.field] = regs[reg.name]
    ov = Evaluator(spec, None).overrides(knobs, base)
    scen = {k: (v.variant_name if hasattr(v, "variant_name") else v) for k, v in ov.items()}
    prof: dict[str, Any] = {"base": str(ov.get("artefacts", "paper"))}
    for k, v in ov.items():
        head, _, rest = k.partition(".")
        if head != "artefacts" or not rest:
            continue
        stage, _, param = rest.partition(".")
        if param:
            prof.setdefault(stage, {})
            if isinstance(prof[stage], dict):
                prof[stage][param] = float(v)
        else:
            prof[stage] = v
    return prof, scen


def _trial_rows(spec: IdentifySpec, r: Mapping[str, Any]) -> list[dict[str, Any]]:
    names = [*r["space"]["knobs"], *r["space"]["registers"]]
    regs = {x.name: x for x in spec.registers}
    out = []
    for t in r["trials"]:
        row: dict[str, Any] = {"restart": t["restart"], "number": t["number"]}
        for n, v in zip(names, t["vector"]):
            row[n] = regs[n].values[int(v)] if n in regs else v
        row["loss"] = t["loss"]
        out.append(row)
    return out


def write_report(
    spec: IdentifySpec, r: Mapping[str, Any], out: Path, command: list[str], wall_s: float
) -> None:
    """Every file of the report folder (see the module docstring)."""
    prov = provenance(
        study=spec.name,
        quick=spec.quick,
        seeds=list(spec.seeds),
        check_seeds=list(spec.check_seeds),
        command=command,
        study_file=spec.source,
        evaluations=r["evaluations"],
        wall_s=wall_s,
    )
    figs = _figures(spec, r, out / "figures")
    write_json(out / "provenance.json", prov)
    write_json(out / "results.json", {"study": spec.name, "study_file": spec.source, "wall_s": wall_s, **r})
    _csv(out / "cells.csv", _cell_table(r))
    _csv(out / "trials.csv", _trial_rows(spec, r))
    _csv(out / "slices.csv", r["fit"]["slices"])
    _csv(
        out / "folds.csv",
        [
            {
                "fold": f["fold"],
                "trials": f["trials"],
                "fit_loss": f["best_loss"],
                "heldout_fitted": f["heldout"]["fitted"],
                "heldout_trivial": f["heldout"]["trivial"],
                **f["point"]["knobs"],
                **{k: str(v) for k, v in f["point"]["registers"].items()},
            }
            for f in r["folds"]
        ],
    )
    if r.get("power"):
        _csv(
            out / "power.csv",
            [
                {
                    "truth": x["truth"],
                    "level": x["level"],
                    "truth_loss": x["truth_loss"],
                    "best_loss": x["best_loss"],
                    "gap": x["gap"],
                    "threshold": x["threshold"],
                    "knobs_recovered": x["recovery"]["knobs_rate"],
                    "registers_recovered": x["recovery"]["registers_rate"],
                    "all_recovered": x["recovery"]["all"],
                    "heldout_wins": x["heldout_wins"],
                    "heldout_folds": x["heldout_folds"],
                }
                for x in r["power"]["rows"]
            ],
        )
    knobs, regs = r["fit"]["point"]["knobs"], r["fit"]["point"]["registers"]
    prof, scen = fitted_profile(spec, knobs, regs)
    name = f"{spec.name}-joint-fit"
    git = prov["git"]
    head = [
        f"# Artefact profile {name!r}: the best point of `capri study "
        f"{spec.name}{' --quick' if spec.quick else ''}`",
        "# (joint fit to Tables 1-2, paper gains). A study result, never a default: use it with --artefacts "
        "FILE.",
        f"# capri-gym {prov['version']}, git commit {git.get('commit')}, fit seeds {list(spec.seeds)}, "
        f"loss {r['fit']['best']['loss']:.4g}, {prov['time_utc']}.",
        "# The true-versus-belief plant errors and the registers are in joint_fit.json.",
    ]
    (out / "joint_fit_profile.yaml").write_text(
        "\n".join(head) + "\n" + yaml.safe_dump(prof, sort_keys=False)
    )
    write_json(
        out / "joint_fit.json",
        {
            "name": name,
            "knobs": knobs,
            "registers": regs,
            "loss": r["fit"]["best"]["loss"],
            "scenario": scen,
            "artefact_profile": prof,
            "provenance": prov,
        },
    )
    (out / "README.md").write_text(_readme(spec, r, figs, prov, wall_s, out))


def _cell_table(r: Mapping[str, Any]) -> list[dict[str, Any]]:
    paper = {(x["controller"], x["column"]): x for x in r["target_view"]}
    views = {n: {(x["controller"], x["column"]): x for x in v} for n, v in r["views"].items()}
    fitted_cells = {tuple(c) for c in r["cells"]}
    dropped = {(d["controller"], d["column"]): d["same_as"] for d in r["dropped"]}
    studied = {c for c, _ in fitted_cells}
    out = []
    for key in sorted(k for k in paper if k[0] in studied):
        p = paper[key]
        role = (
            "fit"
            if key in fitted_cells
            else (f"dropped (= {dropped[key]})" if key in dropped else "not fitted")
        )
        row: dict[str, Any] = {
            "controller": key[0],
            "column": key[1],
            "role": role,
            "paper_failed": p["failed"],
            "paper_err1": p.get("err1"),
            "paper_err2": p.get("err2"),
        }
        for n, v in views.items():
            s = v.get(key) or {}
            row[f"{n}_failed"] = s.get("failed")
            row[f"{n}_err1"], row[f"{n}_err2"] = s.get("err1"), s.get("err2")
        out.append(row)
    return out


# ---- the README ---------------------------------------------------------------------------------
def _readme(
    spec: IdentifySpec,
    r: Mapping[str, Any],
    figs: Sequence[Path],
    prov: Mapping[str, Any],
    wall_s: float,
    out: Path,
) -> str:
    lines = [
        f"# Study: {spec.title}",
        "",
        answer(spec, r),
        "",
        *_question_section(spec),
        *_method_section(spec, r),
        *_power_section(spec, r),
        *_knobs_section(spec, r),
        *_registers_section(spec, r),
        *_folds_section(spec, r),
        *_cells_section(r),
        *_scorecard_section(r),
        "## Remark 4: the tachometer scaling",
        "",
        remark4_text(r),
        "",
        *_figures_section(figs),
        *_fitted_profile_section(spec, out),
        *_provenance_section(spec, r, prov, wall_s, out),
        "## Verdict",
        "",
        verdict_text(spec, r),
        "",
    ]
    return "\n".join(lines)


def _question_section(spec: IdentifySpec) -> list[str]:
    return ["## The question", "", *[f"> {ln}" for ln in spec.question.splitlines()], ""]


def _method_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    fit = r["fit"]
    dropped = ", ".join(f"{LABEL[d['controller']]} {d['column']} (= {d['same_as']})" for d in r["dropped"])
    sets = len(fit["noise_losses"])
    return [
        "## Method",
        "",
        f"The model is the default artefact profile plus motor friction (`{spec.base}`); its knobs (below, "
        "ranges "
        "fixed before any fit) and its registers (the discrete readings of the specification, as categorical "
        "knobs) are fitted together. Every evaluation runs the paper's controllers with the paper's gains "
        "through the compiled scalar core (the specification's bits); the points of a batch share one "
        "`run_batch` call per controller and trajectory, each lane with its own plant, belief and artefacts.",
        "",
        f"**Cells.** Every column of Tables 1-2 on trajectories {list(spec.fit_trajectories)}: "
        f"{len(r['cells'])} "
        f"cells. A column whose paper gains equal the controller's own gains on that trajectory is the same "
        f"experiment and is dropped: {dropped or 'none'}.",
        "",
        "**Loss.** The weighted mean of log10(simulated / paper)^2 over the cells the paper prints as finite "
        f"(err2 weight {spec.loss['err2']:g}, err1 {spec.loss['err1']:g}; a failure there counts as "
        f"{spec.loss['cap_decades']:g} decades and ratios are clipped there too); a cell printed as x must "
        "fail "
        f"(weight {spec.loss['fail']:g}).",
        "",
        f"**Search.** The tuning engine (`tuning.engine.run_study`): {spec.restarts} restarts of "
        f"{SAMPLER_NAMES.get(spec.sampler, spec.sampler)} with their own sampler seeds, {spec.trials} trials "
        f"each in batches of {spec.batch_size}, each starting from the default point; fit seed(s) "
        f"{list(spec.seeds)}. The studies live in `study.db` (SQLite): a rerun resumes them. "
        + budget_text(spec, r.get("budget")),
        "",
        f"**Threshold and ensemble.** The best point's loss on {sets} further seed sets "
        f"({', '.join(str(list(s)) for s in _sets(spec, sets))}) has a standard deviation of "
        f"{_f(fit['noise_sd'])}; the threshold is best + max({spec.ensemble['tolerance']:g} x best, "
        f"{spec.ensemble['noise_factor']:g} x sd, the power test's largest gap) = {_f(fit['best']['loss'])} "
        "+ "
        f"{_f(fit['delta'])} = **{_f(fit['threshold'])}** (the gap: {_f(fit['delta_floor'])}). Every trial "
        "of "
        f"every restart below it is in the ensemble ({fit['ensemble_size']} trials, from restarts "
        f"{fit['ensemble_restarts']}); none is sampled out. The earlier report said its 10 evaluated "
        "ensemble members were the best 10: its code took 10 evenly spaced in loss rank; this method "
        "evaluates no subset.",
        "",
        "**Verdicts.** A knob's accepted values are the ensemble's and those of the slices (one coordinate "
        f"moved from each restart's best, {spec.slice_points} points over its range) below the threshold; "
        "*identified*: their span stays clear of both ends of the range (5 % of it); *upper/lower bound*: it "
        "reaches one end; *not identifiable*: both. A register's accepted values are those in the ensemble "
        "or "
        "in its slices below the threshold. Each restart is also judged alone (its own trials and slices, "
        "its own best + the same margin); `agree` says whether every restart reaches the same verdict.",
        "",
        "**Validation.** Leave one controller out (each controller the paper shows running; C2, which must "
        "fail everywhere, stays in every fit) and leave one trajectory out: each fold is a search with one "
        f"restart's budget ({spec.cv_trials} trials); its best point predicts the held-out cells on the "
        "report "
        f"seeds {list(spec.check_seeds)}. Trivial predictors: a held-out controller's cell is the geometric "
        "mean of the other controllers' paper values in that column; a held-out trajectory's cell is the "
        "geometric mean of the controller's own paper values on the fit trajectories. A fold is one "
        "search (one restart, one fit seed): its held-out loss is a single draw, with no spread; only "
        "the joint fit has restarts to compare.",
        "",
    ]


def _sets(spec: IdentifySpec, n: int) -> list[list[int]]:
    from tuning.experiments.identify.fit import noise_seed_sets

    return [list(s) for s in noise_seed_sets(spec)][:n]


def _power_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    p = r.get("power")
    if not p:
        return []
    rows = []
    for x in p["rows"]:
        kn = x["recovery"]["knobs"]
        missed = [k for k, ok in kn.items() if not ok] + [
            k for k, ok in x["recovery"]["registers"].items() if not ok
        ]
        rows.append(
            [
                x["truth"],
                x["level"],
                _f(x["truth_loss"]),
                _f(x["best_loss"]),
                _f(x["gap"]),
                _f(x["threshold"]),
                f"{sum(kn.values())}/{len(kn)}",
                f"{sum(x['recovery']['registers'].values())}/{len(x['recovery']['registers'])}",
                ", ".join(missed) or "-",
                f"{x['heldout_wins']}/{x['heldout_folds']}",
                f"{_f(x['heldout_fitted'])} / {_f(x['heldout_trivial'])}",
            ]
        )
    summ = [
        [
            s["level"],
            str(s["truths"]),
            f"{s['recovered_all']}/{s['truths']}",
            f"{100 * s['knobs_recovered']:.0f} %",
            f"{100 * s['registers_recovered']:.0f} %",
            f"{s['heldout_wins']}/{s['heldout_folds']}",
            f"{s['truths_beating_trivial']}/{s['truths']}",
        ]
        for s in p["summary"]
    ]
    truths = "; ".join(
        f"*{name}*: "
        + (", ".join(f"{k} = {_f(v)}" for k, v in t["knobs"].items()) or "knob defaults")
        + (f", draw {t['draw']}" if t["draw"] is not None else "")
        + ("".join(f", {k} = {v}" for k, v in t["registers"].items()))
        for name, t in spec.power["truths"].items()
    )
    return [
        "## Power test: could this method find a rig model at all?",
        "",
        f"Synthetic Tables 1-2 were simulated at {len(p['rows']) // max(1, len(p['levels']))} known truths "
        f"({truths}; *paper fit*: the joint fit's best point below), on the target seeds {p['seeds']}; every "
        "running cell's err1 and err2 then moved by the scatter of a level "
        "(`tuning/experiments/identify/power.py`). `residual`: log10 of each value plus a normal draw of sd "
        f"{_f(p['sigma_residual'], 3)} decades = sqrt(the joint fit's best loss on the paper's tables), the "
        "paper's whole misfit read as scatter (an upper bound: model error counts as scatter). `rounding`: "
        "a uniform relative error within the printed precision of the paper's value of that cell (`9` is "
        "8.5-9.5; trailing zeros of an integer are not significant), the least scatter the printed tables "
        "carry (a lower bound). The paper's tables give no repeated runs, so the scatter of the rig itself "
        "lies between the two. The whole pipeline then ran on each synthetic table as on the paper's: the "
        "search (one restart, the same budget), threshold, ensemble and slices, verdicts, and "
        "leave-one-trajectory-out folds (held-out loss against the trivial predictor). Each run is one "
        "draw (one scatter draw, one restart): the rates below are counts over four truths, not "
        "intervals.",
        "",
        "*Gap*: the truth's loss minus the best trial's, on the fit seeds (the fit adapts to the scatter). A "
        "run's threshold is at least the largest gap of the other truths' runs (never its own); the paper "
        f"fit's threshold uses the largest gap of all, {_f(p['delta'])} decades^2. A negative gap means the "
        "search ended above the truth's own loss: it did not find the truth's basin "
        f"({len(_short_searches(r))} of {len(p['rows'])} runs). The *default* truth is also every search's "
        "first trial, so its recovery checks the analysis, not the search.",
        "",
        markdown_table(
            [
                "truth",
                "scatter",
                "truth loss",
                "best loss",
                "gap",
                "threshold",
                "knobs in interval",
                "registers accepted",
                "missed",
                "held-out wins",
                "held-out loss fitted / trivial",
            ],
            rows,
        ),
        "",
        markdown_table(
            [
                "scatter",
                "truths",
                "all recovered",
                "knobs recovered",
                "registers recovered",
                "held-out wins",
                "truths beating trivial",
            ],
            summ,
        ),
        "",
    ]


def _knobs_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    fit = r["fit"]
    rows = []
    for j, (k, v) in enumerate(zip(spec.knobs, fit["verdicts"]["knobs"])):
        per = [p["knobs"][[x["knob"] for x in p["knobs"]].index(k.name)] for p in fit["per_restart"]]
        rows.append(
            [
                k.name,
                f"`{k.field}`",
                f"[{k.lo:g}, {k.hi:g}]{' log' if k.log else ''}",
                k.unit,
                f"{k.default:g}",
                _f(v["best"]),
                ", ".join(_f(b["vector"][j]) for b in fit["restart_bests"]),
                v["verdict"],
                v["text"],
                v["best_at_bound"] or "",
                "; ".join(
                    f"{p['verdict']} {p['text']}" if p["verdict"] != "not identifiable" else p["verdict"]
                    for p in per
                ),
                "yes" if fit["agree"][k.name] else "**no**",
                *_basin_agree(fit, k.name),
            ]
        )
    return [
        "## The joint fit: knobs",
        "",
        f"Best loss {_f(fit['best']['loss'])} (restart {fit['best']['restart']}, trial "
        f"{fit['best']['number']}); "
        "each restart's best: "
        + ", ".join(f"{_f(b['loss'])} (restart {b['restart']})" for b in fit["restart_bests"])
        + f". Threshold {_f(fit['threshold'])}.",
        "",
        markdown_table(
            [
                "knob",
                "field",
                "range",
                "unit",
                "default",
                "best",
                "each restart's best",
                "verdict",
                "interval",
                "at bound",
                "each restart alone",
                "restarts agree",
                *(["basin restarts agree"] if "agree_basin" in fit else []),
            ],
            rows,
        ),
        "",
        *_basin_note(fit),
        "Why each range: " + " ".join(f"**{k.name}**: {k.why}" for k in spec.knobs),
        "",
    ]


def _basin_agree(fit: Mapping[str, Any], name: str) -> list[str]:
    """The column: whether the restarts that found the best basin agree on ``name`` (none for
    results from before that rule; '-' with fewer than two such restarts)."""
    if "agree_basin" not in fit:
        return []
    if len(fit["basin_restarts"]) < 2:
        return ["-"]
    return ["yes" if fit["agree_basin"][name] else "**no**"]


def _basin_note(fit: Mapping[str, Any]) -> list[str]:
    """Which restarts found the best basin (their best within the threshold)."""
    if "basin_restarts" not in fit:
        return []
    b = fit["basin_restarts"]
    return [(f"*Basin restarts*: the restarts whose best is within the threshold, {len(b)} of "
            f"{len(fit['restart_bests'])} ({', '.join(map(str, b)) or 'none'}); a restart stuck in a worse "
            "basin judges another landscape. With fewer than two, their agreement is not judged (-)."), ""]


def _registers_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    fit = r["fit"]
    regs = {x.name: x for x in spec.registers}
    rows = []
    nk = len(r["space"]["knobs"])
    for j, v in enumerate(fit["verdicts"]["registers"], start=nk):
        values = regs[v["register"]].values
        per = [
            p["registers"][[x["register"] for x in p["registers"]].index(v["register"])]
            for p in fit["per_restart"]
        ]
        rows.append(
            [
                v["register"],
                f"`{regs[v['register']].field}`",
                str(fit["point"]["registers"][v["register"]]),
                ", ".join(str(values[int(b["vector"][j])]) for b in fit["restart_bests"]),
                v["verdict"],
                ", ".join(v["accepted"]),
                ", ".join(v["rejected"]) or "-",
                "; ".join(", ".join(p["accepted"]) for p in per),
                "yes" if fit["agree"][v["register"]] else "**no**",
                *_basin_agree(fit, v["register"]),
                regs[v["register"]].why,
            ]
        )
    return [
        "## The joint fit: registers",
        "",
        "Searched as categorical knobs of the same fit (not scored afterwards at fixed knobs).",
        "",
        markdown_table(
            [
                "register",
                "field",
                "best",
                "each restart's best",
                "verdict",
                "accepted",
                "rejected",
                "each restart alone",
                "restarts agree",
                *(["basin restarts agree"] if "agree_basin" in fit else []),
                "the choices",
            ],
            rows,
        ),
        "",
    ]


def _folds_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    rows = [
        [
            f["fold"],
            str(len(f["heldout_cells"])),
            str(f["n_terms"]),
            str(f["trials"]),
            _f(f["best_loss"]),
            _f(f["heldout"]["fitted"]),
            _f(f["heldout"]["trivial"]),
            "yes" if f["heldout"]["fitted"] < f["heldout"]["trivial"] else "no",
        ]
        for f in r["folds"]
    ]
    knob_rows = [[f["fold"], *[_f(f["point"]["knobs"][k.name]) for k in spec.knobs]] for f in r["folds"]]
    knob_rows.append(["joint fit (accepted)", *[v["text"] for v in r["fit"]["verdicts"]["knobs"]]])
    spread = [
        [
            s["knob"],
            _f(s["min"]),
            _f(s["max"]),
            f"[{_f(s['interval'][0])}, {_f(s['interval'][1])}]",
            ", ".join(s["outside"]) or "-",
        ]
        for s in r["fold_spread"]
    ]
    return [
        "## Validation: leave one controller out, leave one trajectory out",
        "",
        markdown_table(
            [
                "fold",
                "held-out cells",
                "terms",
                "trials",
                "fit loss",
                "held-out loss (fitted)",
                "trivial predictor",
                "fitted beats trivial",
            ],
            rows,
        ),
        "",
        "Each fold's fitted knobs:",
        "",
        markdown_table(["fold", *[k.name for k in spec.knobs]], knob_rows),
        "",
        markdown_table(
            ["knob", "folds' min", "folds' max", "joint fit's accepted interval", "folds outside it"], spread
        ),
        "",
        "**Misspecification.** " + _misspecification(r),
        "",
    ]


def _cells_section(r: Mapping[str, Any]) -> list[str]:
    rows = []
    for c in _cell_table(r):
        rows.append(
            [
                LABEL[c["controller"]],
                c["column"],
                c["role"],
                _cell(c["paper_failed"], c["paper_err2"]),
                *[_cell(c[f"{n}_failed"], c[f"{n}_err2"]) for n in r["views"]],
                _cell(c["paper_failed"], c["paper_err1"]),
                *[_cell(c[f"{n}_failed"], c[f"{n}_err1"]) for n in r["views"]],
            ]
        )
    loss = [[ROW_LABEL.get(n, n), _f(v["loss"]), str(v["n_terms"])] for n, v in r["rows"].items()]
    names = [ROW_LABEL.get(n, n) for n in r["views"]]
    return [
        "## Cells",
        "",
        "Loss on the fitted cells (report seeds):",
        "",
        markdown_table(["model", "loss (decades^2)", "terms"], loss),
        "",
        "err2 and err1 per cell (1e-4 rad^2 s; x = failed):",
        "",
        markdown_table(
            [
                "controller",
                "column",
                "role",
                "paper err2",
                *[f"{n} err2" for n in names],
                "paper err1",
                *[f"{n} err1" for n in names],
            ],
            rows,
        ),
        "",
    ]


def _scorecard_section(r: Mapping[str, Any]) -> list[str]:
    sc = r["scorecard"]
    sc_rows = [[k, sc["target"][k], *[sc["rows"][n]["status"][k] for n in sc["rows"]]] for k in sc["target"]]
    sc_rows.append(
        [
            "agreement with the paper's own verdicts",
            "{0}/{0} (n/a not counted)".format(next(iter(sc["rows"].values()))["of"]),
            *[f"{sc['rows'][n]['agree']}/{sc['rows'][n]['of']}" for n in sc["rows"]],
        ]
    )
    return [
        "## Findings scorecard",
        "",
        "The rules of `capri_gym/reproduce/findings.py` on each model's five columns (the transient finding "
        "needs "
        "the offset runs and is left out); the first column is the verdict on the paper's own tables.",
        "",
        markdown_table(["finding", "paper's tables", *[ROW_LABEL.get(n, n) for n in sc["rows"]]], sc_rows),
        "",
    ]


def _figures_section(figs: Sequence[Path]) -> list[str]:
    return ["## Figures", "", *[f"![{p.stem}](figures/{p.name})" for p in figs], ""]


def _fitted_profile_section(spec: IdentifySpec, out: Path) -> list[str]:
    return [
        "## Fitted profile",
        "",
        f"`joint_fit_profile.yaml` (artefact profile `{spec.name}-joint-fit`, usable as `--artefacts "
        f"{out.as_posix()}/joint_fit_profile.yaml`) and `joint_fit.json` (the fitted knobs, registers and "
        "the "
        "scenario as dotted overrides, with provenance). It is a study result, labelled as a fit: the "
        "default "
        "profiles are unchanged. `fitted_profile.yaml` and `fitted.json` beside it are the trajectory-1 fit "
        "of "
        "the earlier method (commit 40df944), kept unchanged because the studies of results/studies/ use "
        "that "
        "profile as one of their rig models.",
        "",
    ]


def _provenance_section(
    spec: IdentifySpec, r: Mapping[str, Any], prov: Mapping[str, Any], wall_s: float, out: Path
) -> list[str]:
    git = prov["git"]
    rerun = shlex.join(["capri", "study", spec.name, *(["--quick"] if spec.quick else [])])
    return [
        "## Provenance and rerun",
        "",
        f"capri-gym {prov['version']}, git commit {git.get('commit')}"
        f"{' (dirty work tree)' if git.get('dirty') else ''}; study file `configs/studies/{spec.name}.yaml` "
        "(as run "
        f"in `results.json`), fit seeds {list(spec.seeds)}, report seeds {list(spec.check_seeds)}, sampler "
        "seed "
        f"{spec.sampler_seed}. " + _wall(out, wall_s, r["evaluations"], prov["host"]),
        "",
        "Data: `results.json`, `cells.csv`, `trials.csv`, `slices.csv`, `folds.csv`, `power.csv`, "
        "`provenance.json`.",
        "",
        "```bash",
        rerun,
        "```",
        "",
        "A rerun resumes the Optuna studies in `study.db` (not committed) and recomputes the analysis; "
        "delete it "
        "to search from scratch.",
        "",
    ]
