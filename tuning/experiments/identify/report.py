"""The report of ``capri study identify``: README, figures, data files, the fitted profile.

The report folder (default ``results/studies/identify/``, ``identify-quick`` with ``--quick``):

=========================  =================================================================
``README.md``              the answer in numbers (first paragraph), knobs and verdicts,
                           registers, validation tables, scorecard, folds, provenance, rerun
``results.json``           every number of the report and the study file as run
``cells.csv``              fit and held-out cells: paper, ideal, default, fitted, ensemble, trivial
``trials.csv``             every trial of the trajectory-1 fit (knob values, loss)
``slices.csv``             the 1-D loss slices through the best point
``registers.csv``          every register combination at the best point
``fitted_profile.yaml``    the fitted artefacts as a named profile (``--artefacts FILE``)
``fitted.json``            the fitted scenario (dotted overrides, plant included) with provenance
``provenance.json``        package version, git commit, libraries, seeds, the command line
``figures/*.png``          loss slices; predicted against paper cells (log-log)
``study.db``               the Optuna studies (SQLite; resumed by a rerun)
=========================  =================================================================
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
from tuning.experiments.identify.fit import identify
from tuning.experiments.identify.study import Evaluator, IdentifySpec, parse_identify
from tuning.experiments.studies.cells import log_run, run_log

__all__ = ["run_identify", "IdentifyRun", "write_report"]

ROW_LABEL = {
    "ideal": "ideal sensors",
    "default": "default profile (paper)",
    "fitted": "fitted model",
    "trivial": "trivial predictor (own fit-trajectory paper value)",
}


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
        text += (
            f"{total:.0f} s ({total / 60:.1f} min) for the {sum(r['evaluations'] for r in runs)} "
            "controller-column evaluations, by "
            + "; ".join(
                f"{r['evaluations']} evaluations in {r['wall_s']:.0f} s at {r['time_utc']} (commit "
                f"{str((r.get('git') or {}).get('commit'))[:10]})"
                for r in runs
            )
            + ". "
        )
    return text + (
        f"This report was written by an invocation of {wall_s:.0f} s ({evaluations} new "
        "evaluations; the others were read from `.cache/`)."
    )


# ---- numbers to text ----------------------------------------------------------------------------
def _f(x: Any, d: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{d}g}"


def _cell(failed: Any, v: Any) -> str:
    return "x" if failed else _f(v)


def answer(spec: IdentifySpec, r: Mapping[str, Any]) -> str:
    """The first paragraph: prediction against the trivial predictor, knobs, registers."""
    v = r["validation"]["rows"]
    fit, triv = v["fitted"]["heldout"], v["trivial"]["heldout"]
    beats = fit < triv
    t = r["fit_trajectory"]
    held = ", ".join(str(x) for x in spec.validate)
    parts = [
        f"Fitted on trajectory {t} only ({len(r['trials'])} trials, best loss {_f(r['best']['loss'])} "
        f"decades^2 against {_f(v['default']['fit'])} for the default profile and {_f(v['ideal']['fit'])} "
        f"for ideal sensors), the model predicts the held-out cells of trajectories {held} with a loss of "
        f"**{_f(fit)}** decades^2 (mean squared log10 ratio, {v['fitted']['n_terms']} terms), against "
        f"**{_f(triv)}** for the trivial predictor (each controller's held-out value = its own "
        f"trajectory-{t} "
        f"value in the paper), {_f(v['default']['heldout'])} for the default profile and "
        f"{_f(v['ideal']['heldout'])} for ideal sensors: the fit "
        + ("**beats** the trivial predictor." if beats else "**does not beat** the trivial predictor.")
    ]
    if r["folds"]:
        fl = "; ".join(
            f"fitted on trajectory {f['fit_trajectory']}: {_f(f['heldout']['fitted'])} against "
            f"{_f(f['heldout']['trivial'])} (trivial)"
            for f in r["folds"]
        )
        wins = sum(f["heldout"]["fitted"] < f["heldout"]["trivial"] for f in r["folds"]) + beats
        parts.append(
            f"Leave-one-trajectory-out: {fl}; the fit beats the trivial predictor in {wins} of "
            f"{len(r['folds']) + 1} folds."
        )
    by: dict[str, list[str]] = {}
    for x in r["verdicts"]:
        by.setdefault(x["verdict"], []).append(
            f"{x['knob']} {x['text']}" if x["verdict"] != "not identifiable" else x["knob"]
        )
    parts.append(
        "Knobs (accepted: loss below the threshold "
        + _f(r["threshold"])
        + "): identified: "
        + (", ".join(by.get("identified", [])) or "none")
        + "; bounded on one side: "
        + (", ".join(by.get("upper bound", []) + by.get("lower bound", [])) or "none")
        + "; not identifiable from these tables: "
        + (", ".join(by.get("not identifiable", [])) or "none")
        + "."
    )
    rej = [
        f"{c['register']} = {c['value']} (loss {_f(c['best_fit_loss'])})"
        for c in r["registers"]["choices"]
        if c["rejected"]
    ]
    und = sorted({c["register"] for c in r["registers"]["choices"] if not c["on_fit"]})
    parts.append(
        "Register choices the paper's trajectory-" + str(t) + " numbers reject at the fitted knob values "
        "(the best loss over every combination holding the choice stays above the threshold): "
        + (", ".join(rej) or "none")
        + (
            f"; not decidable on trajectory {t} (they do not touch its cells): {', '.join(und)}"
            if und
            else ""
        )
        + "."
    )
    flagged = [f"{x['knob']} ({x['best_at_bound']})" for x in r["verdicts"] if x["best_at_bound"]]
    if flagged:
        parts.append("Best value at a bound of its range (flagged): " + ", ".join(flagged) + ".")
    return " ".join(parts)


# ---- figures ------------------------------------------------------------------------------------
def _figures(spec: IdentifySpec, r: Mapping[str, Any], figures: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    figures.mkdir(parents=True, exist_ok=True)
    for old in figures.glob("*.png"):
        old.unlink()
    paths = []
    n = len(spec.knobs)
    cols = 3
    fig, axes = plt.subplots(
        math.ceil(n / cols), cols, figsize=(12, 3.0 * math.ceil(n / cols)), squeeze=False
    )
    verdicts = {v["knob"]: v for v in r["verdicts"]}
    for ax, k in zip(axes.flat, spec.knobs):
        s = r["slices"][k.name]
        ax.plot(s["values"], s["loss"], "o-", color="C0")
        ax.axhline(r["threshold"], color="0.5", ls="--", lw=1)
        ax.axvline(r["best"]["values"][k.name], color="C3", lw=1)
        lo, hi = verdicts[k.name]["interval"]
        ax.axvspan(lo, hi, color="C2", alpha=0.15)
        if k.log:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(f"{k.name} ({k.unit})")
        ax.set_ylabel("loss (decades^2)")
        ax.set_title(f"{k.name}: {verdicts[k.name]['verdict']}", fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle("Loss through the best point, one knob at a time (dashed: threshold; band: accepted)")
    fig.tight_layout()
    paths.append(_save(fig, figures / "loss_slices.png"))
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, metric in zip(axes, ("err2", "err1")):
        for cell in r["validation"]["cells"]:
            p = cell[f"paper_{metric}"]
            if cell["paper_failed"] or p is None:
                continue
            f = cell[f"fitted_{metric}"]
            y = f if f is not None and not cell["fitted_failed"] else 1e4 if metric == "err2" else 1e2
            color = "C0" if cell["fit"] else "C1"
            ax.plot(p, y, "o" if f is not None else "v", color=color, ms=6)
            if metric == "err2" and not cell["fit"] and cell["ensemble_err2_lo"] is not None:
                ax.plot([p, p], [cell["ensemble_err2_lo"], cell["ensemble_err2_hi"]], color=color, lw=1)
            if not cell["fit"]:
                t = cell[f"trivial_{metric}"]
                if t is not None:
                    ax.plot(p * 1.08, t, "x", color="0.4", ms=6)
            ax.annotate(f"{LABEL[cell['controller']]} {cell['column']}", (p, y), fontsize=6, alpha=0.7)
        lims = [1e-3, 1e4] if metric == "err2" else [1e-3, 1e2]
        ax.plot(lims, lims, color="0.7", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"paper {metric} (1e-4 rad^2 s)")
        ax.set_ylabel(f"predicted {metric}")
        ax.plot([], [], "o", color="C0", label=f"fit cells (trajectory {r['fit_trajectory']})")
        ax.plot([], [], "o", color="C1", label="held-out cells (fitted model, bar: ensemble)")
        ax.plot([], [], "x", color="0.4", label="held-out cells (trivial predictor)")
        ax.plot([], [], "v", color="C1", label="failed (drawn at the top)")
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Predicted against the paper's cells")
    fig.tight_layout()
    paths.append(_save(fig, figures / "predicted_vs_paper.png"))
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


def fitted_profile(spec: IdentifySpec, best: Mapping[str, float]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The fitted artefacts as a profile mapping, and the fitted scenario's dotted overrides."""
    ov = Evaluator(spec, None).overrides(best)
    scen = {k: (v.variant_name if k == "belief" else v) for k, v in ov.items()}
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
    write_json(
        out / "results.json",
        {
            "study": spec.name,
            "study_file": spec.source,
            "wall_s": wall_s,
            **{k: v for k, v in r.items() if k != "views"},
            "views": r["views"],
        },
    )
    _csv(out / "cells.csv", r["validation"]["cells"])
    _csv(out / "trials.csv", [{"number": t["number"], **t["values"], "loss": t["loss"]} for t in r["trials"]])
    _csv(
        out / "slices.csv",
        [
            {"knob": k, "value": v, "loss": lo}
            for k, s in r["slices"].items()
            for v, lo in zip(s["values"], s["loss"])
        ],
    )
    _csv(out / "registers.csv", [{**c["registers"], "loss": c["loss"]} for c in r["registers"]["combos"]])
    prof, scen = fitted_profile(spec, r["best"]["values"])
    name = f"{spec.name}-fitted"
    git = prov["git"]
    head = [
        f"# Artefact profile {name!r}: the best point of `capri study {spec.name}"
        f"{' --quick' if spec.quick else ''}` (fitted on trajectory {spec.fit_trajectory} of the paper's",
        "# Table 1, paper gains). A study result, never a default: use it with --artefacts FILE.",
        f"# capri-gym {prov['version']}, git commit {git.get('commit')}, seeds {list(spec.seeds)}, "
        f"loss {r['best']['loss']:.4g}, {prov['time_utc']}.",
        "# The true-versus-belief plant errors of the fit are in fitted.json (scenario overrides).",
    ]
    (out / "fitted_profile.yaml").write_text("\n".join(head) + "\n" + yaml.safe_dump(prof, sort_keys=False))
    write_json(
        out / "fitted.json",
        {
            "name": name,
            "knobs": r["best"]["values"],
            "loss": r["best"]["loss"],
            "scenario": scen,
            "artefact_profile": prof,
            "registers": spec.default_registers,
            "provenance": prov,
        },
    )
    (out / "README.md").write_text(_readme(spec, r, figs, prov, wall_s, out))


def _readme(
    spec: IdentifySpec,
    r: Mapping[str, Any],
    figs: Sequence[Path],
    prov: Mapping[str, Any],
    wall_s: float,
    out: Path,
) -> str:
    lines = [
        *_question_section(spec, r),
        *_method_section(spec, r),
        *_knobs_section(spec, r),
        *_registers_section(spec, r),
        *_validation_section(r),
        *_scorecard_section(r),
        *_folds_section(spec, r),
        *_figures_section(figs),
        *_fitted_profile_section(spec, out),
        *_provenance_section(spec, r, prov, wall_s, out),
    ]
    return "\n".join(lines)


def _question_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    """The title, the answer paragraph and the study's question."""
    return [
        f"# Study: {spec.title}{' (quick variant)' if spec.quick else ''}",
        "",
        answer(spec, r),
        "",
        "## The question",
        "",
        *[f"> {ln}" for ln in spec.question.splitlines()],
        "",
    ]


def _method_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    """The method: model, loss, fit, the near-optimal ensemble and the knob verdict rules."""
    t = r["fit_trajectory"]
    best = r["best"]
    eh = r["validation"]["ensemble_heldout"]
    return [
        "## Method",
        "",
        f"The model is the default artefact profile plus motor friction (`{spec.base}`), with the knobs "
        f"below set "
        "by the fit. Every evaluation runs the paper's controllers "
        f"({', '.join(LABEL[c] for c in spec.controllers)}) "
        "with the paper's gains through the batched evaluator (`Scenario.lane_inputs`, one compiled "
        "`run_batch` call "
        f"per controller and column) on the noise seeds {list(spec.seeds)}; a cell is the mean over the "
        f"seeds that did "
        "not fail (failed when half of them fail). The loss is the weighted mean of log10(simulated / "
        "paper)^2 over "
        f"the cells the paper prints as finite (err2 weight {spec.loss['err2']:g}, err1 "
        f"{spec.loss['err1']:g}; a "
        f"failure there counts as {spec.loss['cap_decades']:g} decades, ratios are clipped there too); a "
        f"cell printed "
        f"as x (C2) must fail (weight {spec.loss['fail']:g}, {spec.loss['cap_decades']:g} decades when it "
        f"runs). "
        f"The fit uses trajectory {t} only (columns {', '.join(r['fit_columns'])}): Optuna "
        f"{spec.sampler.upper()} "
        f"(seed {spec.sampler_seed}, the default point as the first trial) over the continuous knobs, "
        f"registers at "
        "their defaults, stored in `study.db` (SQLite: a rerun resumes it).",
        "",
        f"Best loss {_f(best['loss'])} (trial {best['number']}); the same point on the seeds "
        f"{list(spec.check_seeds)}: "
        f"{_f(r['check_loss'])} (noise {_f(r['noise'])}). Threshold = best + "
        f"max({spec.ensemble['tolerance']:g} x best, "
        f"{spec.ensemble['noise_factor']:g} x noise) = **{_f(r['threshold'])}**. The near-optimal ensemble "
        f"is every "
        f"trial below it: {len(r['ensemble'])} trials (the best {r['ensemble_evaluated']} were evaluated on "
        f"the "
        "held-out cells; their held-out loss spans "
        f"{_f(min(eh)) if eh else '-'}-{_f(max(eh)) if eh else '-'}).",
        "",
        "A knob's accepted values are the slice points below the threshold (one knob moved from the best "
        "point, "
        f"{spec.slice_points} points over its range) and the ensemble's values; their span is its interval. "
        "*Identified*: the interval stays clear of both ends of the range (5 % of it); *upper/lower bound*: "
        "it "
        "reaches one end; *not identifiable*: it spans the range. `at bound` flags a best value within 2 % "
        "of an end.",
        "",
    ]


def _knobs_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    """The knobs table: ranges, defaults, best values and verdicts."""
    verdicts = {v["knob"]: v for v in r["verdicts"]}
    knob_rows = [
        [
            k.name,
            f"`{k.field}`",
            f"[{k.lo:g}, {k.hi:g}]{' log' if k.log else ''}",
            k.unit,
            f"{k.default:g}",
            _f(r["best"]["values"][k.name]),
            verdicts[k.name]["verdict"],
            verdicts[k.name]["text"],
            verdicts[k.name]["best_at_bound"] or "",
            k.why,
        ]
        for k in spec.knobs
    ]
    return [
        "## Knobs (ranges fixed before the fit)",
        "",
        markdown_table(
            [
                "knob",
                "field",
                "range",
                "unit",
                "default",
                "best",
                "verdict",
                "interval",
                "at bound",
                "why this range",
            ],
            knob_rows,
        ),
        "",
    ]


def _registers_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    """The register choices: the enumeration, what it leaves out, and the per-choice table."""
    t = r["fit_trajectory"]
    regs = r["registers"]
    return [
        "## Register choices",
        "",
        f"Every combination of the {len(regs['fit_registers'])} registers that touch trajectory "
        f"{t}'s cells "
        f"({', '.join(regs['fit_registers'])}) was evaluated once at the best point: {len(regs['combos'])} "
        "evaluations, no sub-fit per combination (the continuous knobs stay at the point fitted with the "
        "default "
        f"registers). Best combination: `{regs['best_combo']['registers']}` (loss "
        f"{_f(regs['best_combo']['loss'])}). A choice is *rejected* when the best loss of every "
        f"combination "
        "holding it is above the threshold. Registers that do not touch the fit cells "
        f"({', '.join(regs['heldout_registers']) or 'none'}) can only be judged on held-out "
        f"cells: each "
        "value's held-out loss (one register changed from the defaults) is given. Deciding cells: the three "
        "terms that "
        "change most from the defaults (the default's value -> this choice's, paper value). A cell "
        "is simulated once per distinct scenario, controller and options (the evaluation cache), so the "
        "product costs far fewer runs than combinations.",
        "",
        "Not in the enumeration: the register items the code does not make configurable (M1, M2, M15-M20: "
        "one reading each in the specification) and M21 (trajectory 2 as printed): the register names no "
        "alternative trajectory 2, and its configurable readings are M8 and M9, which are enumerated.",
        "",
        markdown_table(
            [
                "register",
                "choice",
                f"best loss (traj {t}, any combination)",
                "loss, this change alone",
                "held-out loss, this change alone",
                "status",
                "fails on the fit cells",
                "deciding cells",
            ],
            _register_rows(r),
        ),
        "",
    ]


def _register_rows(r: Mapping[str, Any]) -> list[list[str]]:
    """The rows of the register-choices table, one per register value."""
    rows = []
    for c in r["registers"]["choices"]:
        status = ("rejected" if c["rejected"] else "accepted") if c["on_fit"] else "not on the fit cells"
        rows.append(
            [
                c["register"],
                f"{c['value']}{' (default)' if c['default'] else ''}",
                _f(c["best_fit_loss"]),
                _f(c["flip_fit_loss"]),
                _f(c["heldout_loss"]),
                status,
                ", ".join(c["fails_on_fit"]) or "",
                "; ".join(c["deciding"]),
            ]
        )
    return rows


def _validation_section(r: Mapping[str, Any]) -> list[str]:
    """The validation on the held-out cells: the loss per model and the err2 per cell."""
    t = r["fit_trajectory"]
    v = r["validation"]["rows"]
    hcols = sorted({int(c[0]) for c in r["heldout_columns"]})
    val_rows = [
        [ROW_LABEL.get(n, n), _f(x["fit"]), _f(x["heldout"]), *[_f(x.get(f"traj{h}")) for h in hcols]]
        for n, x in v.items()
    ]
    names = [n for n in v if n != "trivial"]
    return [
        "## Validation on the held-out cells",
        "",
        f"Loss (decades^2) on the fit cells (trajectory {t}) and on the held-out cells. The trivial "
        f"predictor gives "
        f"each held-out cell the controller's own trajectory-{t} paper value.",
        "",
        markdown_table(
            ["model", f"fit cells (traj {t})", "held-out cells", *[f"traj {h}" for h in hcols]], val_rows
        ),
        "",
        "err2 per cell (1e-4 rad^2 s; x = failed; the fitted model's held-out cells show the ensemble's "
        "range):",
        "",
        markdown_table(
            [
                "controller",
                "column",
                "role",
                "paper",
                *[ROW_LABEL.get(n, n) for n in names],
                "trivial predictor",
            ],
            _cell_rows(r, names),
        ),
        "",
    ]


def _cell_rows(r: Mapping[str, Any], names: Sequence[str]) -> list[list[str]]:
    """The rows of the err2-per-cell table, with the ensemble's range on the fitted held-out cells."""
    cells = []
    for c in r["validation"]["cells"]:
        ens = (
            ""
            if c["fit"] or c["ensemble_err2_lo"] is None
            else f" [{_f(c['ensemble_err2_lo'])}-{_f(c['ensemble_err2_hi'])}]"
        )
        if not c["fit"] and c["ensemble_failed"]:
            ens += f" ({c['ensemble_failed']}/{r['ensemble_evaluated']} failed)"
        cells.append(
            [
                LABEL[c["controller"]],
                c["column"],
                "fit" if c["fit"] else "held out",
                _cell(c["paper_failed"], c["paper_err2"]),
                *[_cell(c[f"{n}_failed"], c[f"{n}_err2"]) + (ens if n == "fitted" else "") for n in names],
                _cell(c["trivial_failed"], c["trivial_err2"]),
            ]
        )
    return cells


def _scorecard_section(r: Mapping[str, Any]) -> list[str]:
    """The findings scorecard: each finding's verdict per model against the paper's tables."""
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


def _folds_section(spec: IdentifySpec, r: Mapping[str, Any]) -> list[str]:
    """The leave-one-trajectory-out table: the held-out loss of each fold."""
    models = ("ideal", "default", "fitted", "trivial")
    v = r["validation"]["rows"]
    fold_rows = [
        [
            f"trajectory {r['fit_trajectory']} (main fit)",
            ", ".join(r["heldout_columns"]),
            *[_f(v[n]["heldout"]) for n in models],
        ]
    ]
    for f in r["folds"]:
        fold_rows.append(
            [
                f"trajectory {f['fit_trajectory']} ({f['trials']} trials)",
                ", ".join(f["heldout_columns"]),
                *[_f(f["heldout"].get(n)) for n in models],
            ]
        )
    return [
        "## Leave-one-trajectory-out",
        "",
        f"Each fold fits the knobs on one trajectory's columns ({spec.cv_trials} trials for the extra "
        f"folds) and "
        "predicts the other trajectories' columns; the trivial predictor of a fold is each controller's "
        "paper value "
        "on the fold's fit trajectory (own gains).",
        "",
        markdown_table(
            [
                "fitted on",
                "held-out columns",
                "ideal sensors",
                "default profile",
                "fitted model",
                "trivial predictor",
            ],
            fold_rows,
        ),
        "",
    ]


def _figures_section(figs: Sequence[Path]) -> list[str]:
    """The figures, one image link each."""
    return ["## Figures", "", *[f"![{p.stem}](figures/{p.name})" for p in figs], ""]


def _fitted_profile_section(spec: IdentifySpec, out: Path) -> list[str]:
    """Where the fitted profile is and how to use it."""
    return [
        "## Fitted profile",
        "",
        f"`fitted_profile.yaml` (artefact profile `{spec.name}-fitted`, usable as `--artefacts "
        f"{out.as_posix()}/fitted_profile.yaml`) and `fitted.json` (the whole "
        "fitted scenario as dotted overrides, with provenance). It is a study result: the default profiles "
        "are unchanged.",
        "",
    ]


def _provenance_section(
    spec: IdentifySpec, r: Mapping[str, Any], prov: Mapping[str, Any], wall_s: float, out: Path
) -> list[str]:
    """Provenance, wall time, the data files and the rerun command."""
    git = prov["git"]
    rerun = shlex.join(["capri", "study", spec.name, *(["--quick"] if spec.quick else [])])
    return [
        "## Provenance and rerun",
        "",
        f"capri-gym {prov['version']}, git commit "
        f"{git.get('commit')}{' (dirty work tree)' if git.get('dirty') else ''}; "
        f"study file `configs/studies/{spec.name}.yaml` (as run in `results.json`), seeds "
        f"{list(spec.seeds)} and "
        f"{list(spec.check_seeds)}, sampler seed {spec.sampler_seed}. "
        + _wall(out, wall_s, r["evaluations"], prov["host"]),
        "",
        "Data: `results.json`, `cells.csv`, `trials.csv`, `slices.csv`, `registers.csv`, `provenance.json`.",
        "",
        "```bash",
        rerun,
        "```",
        "",
        "A rerun resumes the Optuna studies in `study.db` and reads the evaluations back from `.cache/` (not "
        "committed); delete both to recompute from scratch.",
        "",
    ]
