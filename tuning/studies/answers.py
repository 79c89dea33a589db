"""The answer of each study, in numbers, computed from its table (:func:`report.table`).

Each report kind (``stiffness``, ``period``, ``sensors``, ``uncertainty``) turns the rows into
a :class:`Section`: Markdown lines, the figures it drew and the numbers as plain data (stored
in ``results.json``). The rules are written here once; a gain set that failed at a cell
(half of its seeds or more) never counts as a value.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.metrics import FAIL_ERR2
from capri_gym.model.dynamics import flexible_mode
from capri_gym.model.params import PlantParams
from capri_gym.scenario import Scenario
from tuning.studies.engine import RunStats
from tuning.studies.report import Row, _pyplot, fmt, plot_err2, plot_metric, select
from tuning.studies.spec import StudySpec, salib_problem

__all__ = ["Section", "REPORTS", "fixed_gains", "failure_summary", "what_ran"]

FLEX = ("spb", "c1", "c3", "c4")


@dataclass
class Section:
    """Markdown lines, figure paths and the numbers of an answer."""

    lines: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)


def _ok(r: Row | None) -> bool:
    return r is not None and not r["failed"] and math.isfinite(r["err2_mean"])


def _err2(r: Row | None) -> float:
    return r["err2_mean"] if _ok(r) else math.nan


def _one(rows: Sequence[Row], **where: Any) -> Row | None:
    rs = select(rows, **where)
    return rs[0] if rs else None


def _cases(rows: Sequence[Row]) -> list[tuple[Any, str]]:
    return list(dict.fromkeys((r["trajectory"], r["artefacts"]) for r in rows))


def _ctrls(rows: Sequence[Row]) -> list[str]:
    return list(dict.fromkeys(r["controller"] for r in rows))


def _gain_sets(rows: Sequence[Row]) -> list[str]:
    return list(dict.fromkeys(r["gains"] for r in rows))


def _nominal_value(spec: StudySpec, axis: str) -> Any:
    return spec.nominal.get(axis)


# ---- stiffness ----------------------------------------------------------------------------------
def _flex_hz() -> Callable[[np.ndarray], np.ndarray]:
    p = PlantParams.default()
    c = flexible_mode(p) / (2 * math.pi * math.sqrt(p.k))  # omega is proportional to sqrt(k)
    return lambda k: c * np.sqrt(np.maximum(np.asarray(k, dtype=float), 1e-12))


def stiffness(spec: StudySpec, rows: Sequence[Row], figures: Path) -> Section:
    """Below which k the flexible-joint designs beat SLI by 2x (re-tuned), where SLI fails."""
    sec = Section()
    axis = "plant.k"
    f = _flex_hz()
    c = float(f(1.0))
    secondary = (lambda k: f(k), lambda hz: (np.asarray(hz, dtype=float) / c) ** 2, "flexible mode (Hz)")
    ks = sorted({r[axis] for r in rows})
    gains = "retuned" if "retuned" in _gain_sets(rows) else "frozen"
    numbers: dict[str, Any] = {"k": ks, "flexible_mode_hz": [float(f(k)) for k in ks], "cases": {}}
    for traj, art in _cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        sec.figures.append(
            plot_err2(
                rs,
                axis,
                figures / f"err2_traj{traj}_{art}.png",
                f"err2 against joint stiffness, trajectory {traj}, {art} sensors",
                nominal=_nominal_value(spec, axis),
                secondary=secondary,
                xlabel="joint stiffness k (N m/rad)",
            )
        )
        case: dict[str, Any] = {}
        for g in _gain_sets(rs):
            sli = {k: _one(rs, controller="sli", gains=g, **{axis: k}) for k in ks}
            beats: dict[str, Any] = {}
            for d in (x for x in FLEX if x in _ctrls(rs)):
                wins = []
                for k in ks:
                    rd = _one(rs, controller=d, gains=g, **{axis: k})
                    wins.append(_ok(rd) and (not _ok(sli[k]) or 2.0 * _err2(rd) <= _err2(sli[k])))
                below = None
                for k, w in zip(ks, wins):
                    if not w:
                        break
                    below = k
                beats[d] = {"below_k": below, "wins_at_k": [k for k, w in zip(ks, wins) if w]}
            case[g] = {
                "beats_sli_2x": beats,
                "sli_fails_at_k": [k for k in ks if sli[k] is not None and not _ok(sli[k])],
                "err2": {
                    ctrl: [_err2(_one(rs, controller=ctrl, gains=g, **{axis: k})) for k in ks]
                    for ctrl in _ctrls(rs)
                },
            }
        numbers["cases"][f"traj{traj}/{art}"] = case
    sec.numbers = numbers
    sec.lines += [
        f"k on a log grid of {len(ks)} points from {fmt(ks[0])} to {fmt(ks[-1])} N m/rad "
        f"(flexible mode {fmt(float(f(ks[0])))}-{fmt(float(f(ks[-1])))} Hz); the rig has k = "
        f"{fmt(_nominal_value(spec, axis))} N m/rad ({fmt(float(f(_nominal_value(spec, axis) or 50)))} Hz). "
        f"Gains: {_gain_text(spec)}.",
        "",
    ]
    sec.lines += [
        "Largest k below which each flexible-joint design beats SLI by 2x in err2 at every grid "
        "point (k = x: not even at the smallest k; SLI failing counts as beaten), with "
        f"{gains} gains, and the k where SLI itself fails:",
        "",
    ]
    head = "| trajectory / sensors | " + " | ".join(d.upper() for d in FLEX) + " | SLI fails at k |"
    sec.lines += [head, "|" + " --- |" * (len(FLEX) + 2)]
    for key, case in numbers["cases"].items():
        c_ = case.get(gains, {})
        b = c_.get("beats_sli_2x", {})
        cells = [fmt(b.get(d, {}).get("below_k")) if d in b else "-" for d in FLEX]
        fails = ", ".join(fmt(k) for k in c_.get("sli_fails_at_k", [])) or "nowhere"
        sec.lines.append(f"| {key} | " + " | ".join(cells) + f" | {fails} |")
    sec.lines += ["", f"err2 ({gains} gains, 1e-4 rad^2 s; x = failed) per k:", ""]
    for key, case in numbers["cases"].items():
        e = case.get(gains, {}).get("err2", {})
        sec.lines += [
            f"**{key}**",
            "",
            "| k (N m/rad) | f (Hz) | " + " | ".join(c.upper() for c in e) + " |",
            "|" + " --- |" * (len(e) + 2),
        ]
        for i, k in enumerate(ks):
            sec.lines.append(
                f"| {fmt(k)} | {fmt(float(f(k)))} | " + " | ".join(fmt(e[c][i]) for c in e) + " |"
            )
        sec.lines.append("")
    sec.lines += _stiffness_headline(numbers, gains)
    return sec


def _stiffness_headline(numbers: dict[str, Any], gains: str) -> list[str]:
    out = []
    for key, case in numbers["cases"].items():
        b = case.get(gains, {}).get("beats_sli_2x", {})
        best = (
            max((v["below_k"], d) for d, v in b.items() if v["below_k"] is not None)
            if any(v["below_k"] is not None for v in b.values())
            else None
        )
        fails = case.get(gains, {}).get("sli_fails_at_k", [])
        s = (
            f"- {key}: "
            + (
                f"{best[1].upper()} beats SLI by 2x for every k <= {fmt(best[0])} N m/rad"
                if best
                else "no flexible-joint design beats SLI by 2x from the smallest k on"
            )
            + "; SLI "
            + (f"fails at k = {', '.join(fmt(k) for k in fails)}" if fails else "never fails")
            + "."
        )
        out.append(s)
    return ["Answer:", "", *out]


def _gain_text(spec: StudySpec) -> str:
    r = spec.retune
    s = f"frozen `{spec.frozen}` (solid lines)"
    if r is not None:
        s += (
            f" and re-tuned at every point (dashed; {r.sampler}, {r.trials} trials in batches of "
            f"{r.batch_size} on {r.seeds} tuning seed(s), started from the paper's gains and the gains "
            "tuned at the nearest point)"
        )
    return s


# ---- period -------------------------------------------------------------------------------------
def period(spec: StudySpec, rows: Sequence[Row], figures: Path) -> Section:
    """The largest period keeping err2 within 2x of the 1 ms value; C2 at 0.2 ms."""
    sec = Section()
    axis = next(a.field for s in spec.sweeps for a in s.axes)
    nominal = float(_nominal_value(spec, axis) or 1e-3)
    Ts = sorted({r[axis] for r in rows})
    numbers: dict[str, Any] = {"Ts_s": Ts, "cases": {}}
    for traj, art in _cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        sec.figures.append(
            plot_err2(
                rs,
                axis,
                figures / f"err2_traj{traj}_{art}.png",
                f"err2 against the control period, trajectory {traj}, {art} sensors",
                nominal=nominal * 1e3,
                x_of=lambda r: r[axis] * 1e3,
                xlabel="control period Ts (ms)",
            )
        )
        case: dict[str, Any] = {}
        for g in _gain_sets(rs):
            per: dict[str, Any] = {}
            for ctrl in _ctrls(rs):
                e = {t: _one(rs, controller=ctrl, gains=g, **{axis: t}) for t in Ts}
                ref = e.get(nominal)
                largest = None
                if _ok(ref):
                    for t in (t for t in Ts if t >= nominal):
                        if not (_ok(e[t]) and _err2(e[t]) <= 2.0 * _err2(ref)):
                            break
                        largest = t
                ok_at = [t for t in Ts if _ok(e[t])]
                per[ctrl] = {
                    "err2_at_nominal": _err2(ref),
                    "largest_within_2x_s": largest,
                    "works_at_s": ok_at,
                    "err2": [_err2(e[t]) for t in Ts],
                    "n_failed": [None if e[t] is None else e[t]["n_failed"] for t in Ts],
                    "seeds": [None if e[t] is None else e[t]["seeds"] for t in Ts],
                }
            case[g] = per
        numbers["cases"][f"traj{traj}/{art}"] = case
    sec.numbers = numbers
    gains = "retuned" if "retuned" in _gain_sets(rows) else "frozen"
    sec.lines += [
        f"Control periods {', '.join(fmt(t * 1e3) for t in Ts)} ms (RK4 substeps of at most "
        f"0.5 ms); the rig runs at {fmt(nominal * 1e3)} ms. Gains: {_gain_text(spec)}.",
        "",
    ]
    for key, case in numbers["cases"].items():
        per = case.get(gains, {})
        sec.lines += [
            f"**{key}** ({gains} gains): err2 (1e-4 rad^2 s; x = failed) and the largest period "
            f"keeping err2 within 2x of the {fmt(nominal * 1e3)} ms value",
            "",
            "| controller | " + " | ".join(f"{fmt(t * 1e3)} ms" for t in Ts) + " | largest (ms) |",
            "|" + " --- |" * (len(Ts) + 2),
        ]
        for ctrl, v in per.items():
            lg = v["largest_within_2x_s"]
            sec.lines.append(
                f"| {ctrl.upper()} | "
                + " | ".join(fmt(x) for x in v["err2"])
                + f" | {fmt(None if lg is None else lg * 1e3)} |"
            )
        sec.lines.append("")
    sec.lines += ["Answer:", ""]
    for key, case in numbers["cases"].items():
        per = case.get(gains, {})
        parts = []
        for ctrl, v in per.items():
            lg = v["largest_within_2x_s"]
            if lg is not None:
                parts.append(f"{ctrl.upper()} {fmt(lg * 1e3)} ms")
            else:
                works = v["works_at_s"]
                parts.append(
                    f"{ctrl.upper()} "
                    + (
                        f"needs <= {fmt(max(works) * 1e3)} ms (fails at {fmt(nominal * 1e3)} ms)"
                        if works
                        else "fails at every period"
                    )
                )
        sec.lines.append(f"- {key}: largest period within 2x: " + "; ".join(parts) + ".")
        c2 = per.get("c2")
        if c2 is not None:
            t0 = Ts[0]
            i0 = 0
            sec.lines.append(
                f"  C2 at {fmt(t0 * 1e3)} ms: "
                + (
                    f"stabilised, err2 {fmt(c2['err2'][i0])}"
                    if math.isfinite(c2["err2"][i0])
                    else f"not stabilised ({c2['n_failed'][i0]}/{c2['seeds'][i0]} seeds failed)"
                )
                + "."
            )
    return sec


# ---- sensors ------------------------------------------------------------------------------------
def sensors(spec: StudySpec, rows: Sequence[Row], figures: Path) -> Section:
    """By what factor each controller's chattering drops; whether C1 and C3 become competitive."""
    sec = Section()
    base = [r for r in rows if r["nominal"]]
    numbers: dict[str, Any] = {"cases": {}}
    axes = [(s.name, a) for s in spec.sweeps for a in s.axes]
    for traj, art in _cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        for sname, a in axes:
            sw = [r for r in rs if r["sweep"] == sname]
            if len({r[a.field] for r in sw}) < 2:
                continue
            vals = sorted({r[a.field] for r in sw}, key=lambda v: (isinstance(v, bool), v))
            num = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
            pos = {v: i for i, v in enumerate(vals)}
            kw: dict[str, Any] = {
                "log_x": num and a.log or (num and min(vals) > 0 and max(vals) / min(vals) > 20)
            }
            if not num:
                kw.update(
                    x_of=lambda r, f=a.field, p=pos: p[r[f]],
                    log_x=False,
                    ticks=[(i, str(v)) for v, i in pos.items()],
                )
            kw["xlabel"] = a.label
            nom = spec.nominal.get(a.field)
            if nom is not None and num:
                kw["nominal"] = nom
            sec.figures.append(
                plot_err2(
                    sw,
                    a.field,
                    figures / f"err2_{sname}_traj{traj}_{art}.png",
                    f"err2 against {a.label}, trajectory {traj}",
                    **kw,
                )
            )
            sec.figures.append(
                plot_metric(
                    sw,
                    a.field,
                    figures / f"chattering2_{sname}_traj{traj}_{art}.png",
                    f"Ic2 chattering against {a.label}, trajectory {traj}",
                    metric="chattering2_mean",
                    ylabel="chattering Ic2 (A/sample)",
                    **kw,
                )
            )
        sec.figures.append(
            _sensor_bars(
                rs,
                axes,
                figures / f"chattering2_all_traj{traj}_{art}.png",
                f"Ic2 chattering per sensor setting, trajectory {traj}, {art} base",
            )
        )
        case: dict[str, Any] = {}
        for g in _gain_sets(rs):
            per: dict[str, Any] = {}
            for ctrl in _ctrls(rs):
                b = next(
                    (
                        r
                        for r in base
                        if r["controller"] == ctrl
                        and r["gains"] == g
                        and r["trajectory"] == traj
                        and r["artefacts"] == art
                    ),
                    None,
                )
                pts = []
                for r in select(rs, controller=ctrl, gains=g):
                    if r["nominal"]:
                        continue
                    ch0 = b["chattering2_mean"] if _ok(b) else math.nan
                    factor = ch0 / r["chattering2_mean"] if _ok(r) and r["chattering2_mean"] > 0 else math.nan
                    pts.append(
                        {
                            "point": r["point"],
                            "setting": _setting(r, axes),
                            "factor": factor,
                            "err2": _err2(r),
                            "chattering2": r["chattering2_mean"] if _ok(r) else math.nan,
                        }
                    )
                fin = [p for p in pts if math.isfinite(p["factor"])]
                best = max(fin, key=lambda p: p["factor"]) if fin else None
                per[ctrl] = {
                    "baseline_chattering2": b["chattering2_mean"] if _ok(b) else math.nan,
                    "baseline_err2": _err2(b),
                    "points": pts,
                    "best": best,
                }
            case[g] = per
        numbers["cases"][f"traj{traj}/{art}"] = case
    sec.numbers = numbers
    sec.lines += [
        "Sensor changes against the rig's chain (potentiometer 1.5 mrad RMS on p12, 50 Hz "
        "p12' estimate, clipping tachometers): an incremental encoder on p12 (x4 quadrature, no "
        "noise), other cut-offs of the p12' estimate, tachometers without clipping, and all "
        f"three at once. Gains: {_gain_text(spec)}. A model-based p12' observer is not in this "
        "study (it needs a new stage in the compiled core).",
        "",
    ]
    for key, case in numbers["cases"].items():
        for g, per in case.items():
            what = (
                "the same paper gains, so only the sensors change"
                if g == "frozen"
                else "gains re-tuned for each sensor chain"
            )
            sec.lines += [
                f"**{key}, {g} gains** ({what}): Ic2 chattering (A/sample) and err2 (1e-4 rad^2 s) with "
                "the rig's chain and with all three changes, the factor by which the chattering drops, "
                "and the largest drop over every setting",
                "",
                "| controller | chattering (rig) | err2 (rig) | chattering (all three) | drop (all three) | "
                "err2 (all three) | largest drop | at | err2 there |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            ]
            for ctrl, v in per.items():
                b = v["best"]
                c = next((p for p in v["points"] if p["point"].startswith("combined")), None)
                sec.lines.append(
                    f"| {ctrl.upper()} | {fmt(v['baseline_chattering2'])} | {fmt(v['baseline_err2'])} | "
                    f"{fmt(c['chattering2']) if c else '-'} | {fmt(c['factor']) if c else '-'} | "
                    f"{fmt(c['err2']) if c else '-'} | "
                    f"{fmt(b['factor']) if b else 'x'} | {b['setting'] if b else '-'} | "
                    f"{fmt(b['err2']) if b else 'x'} |"
                )
            sec.lines.append("")
            sec.lines += _competitive(per, f"{key}, {g} gains")
    return sec


def _sensor_bars(rows: Sequence[Row], axes: Sequence[tuple[str, Any]], path: Path, title: str) -> Path:
    """Ic2 chattering (log) per controller at every sensor setting (frozen: solid, re-tuned: hatched)."""
    plt = _pyplot()
    points = list(dict.fromkeys(r["point"] for r in rows))
    ctrls = _ctrls(rows)
    sets = _gain_sets(rows)
    fig, ax = plt.subplots(figsize=(min(14.0, max(7.0, 0.8 * len(points))), 4.8), constrained_layout=True)
    w = 0.8 / max(1, len(ctrls) * len(sets))
    labels = []
    for i, p in enumerate(points):
        r0 = next(r for r in rows if r["point"] == p)
        labels.append(("rig" if r0["nominal"] else _setting(r0, axes) or p).replace("tachometer ", "tach "))
        for j, c in enumerate(ctrls):
            for k, g in enumerate(sets):
                r = _one(rows, point=p, controller=c, gains=g)
                x = i + (j * len(sets) + k) * w
                if r is None or not _ok(r):
                    ax.plot(x, 1e-4, "x", color=f"C{j}", ms=6)
                    continue
                ax.bar(
                    x,
                    r["chattering2_mean"],
                    w,
                    color=f"C{j}",
                    hatch="//" if g == "retuned" else None,
                    label=f"{c.upper()} {g}" if i == 0 else None,
                    edgecolor="k",
                    lw=0.3,
                )
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(points)) + 0.4 - w / 2, labels, rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("chattering Ic2 (A/sample); x = failed")
    ax.set_title(title)
    ax.legend(fontsize=6, ncol=3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _setting(r: Row, axes: Sequence[tuple[str, Any]]) -> str:
    return ", ".join(
        f"{a.label}={r[a.field]}" for s, a in axes if s == r["sweep"] and r.get(a.field) is not None
    )


def _competitive(per: dict[str, Any], key: str) -> list[str]:
    """C1 and C3 at the combined point against PD, SLI, SPB, C4."""
    out = []
    comb = {
        c: next((p for p in v["points"] if p["point"].startswith("combined")), None) for c, v in per.items()
    }
    if not any(comb.values()):
        return out
    ref = {c: comb[c]["err2"] for c in ("pd", "sli") if comb.get(c) and math.isfinite(comb[c]["err2"])}
    best_ref = min(ref.values()) if ref else math.nan
    for c in ("c1", "c3"):
        p = comb.get(c)
        if p is None:
            continue
        e = p["err2"]
        verdict = (
            "competitive"
            if math.isfinite(e) and (not math.isfinite(best_ref) or e <= 2 * best_ref)
            else "not competitive"
        )
        out.append(
            f"- {key}, all three sensor changes: {c.upper()} err2 {fmt(e)} against the best of PD/SLI "
            f"{fmt(best_ref)}: {verdict} (rule: err2 within 2x of the better of PD and SLI); "
            + (
                f"chattering down {fmt(p['factor'])}x."
                if math.isfinite(p["factor"])
                else "with the rig's chain it fails, here it runs."
            )
        )
    return out + [""]


# ---- uncertainty --------------------------------------------------------------------------------
def uncertainty(spec: StudySpec, rows: Sequence[Row], figures: Path) -> Section:
    """Failure rate, err2 degradation, most sensitive parameter (Morris/Sobol), per controller."""
    sec = Section()
    numbers: dict[str, Any] = {"cases": {}}
    mc = next((s for s in spec.sweeps if s.design in ("morris", "sobol", "random")), None)
    oat = next((s for s in spec.sweeps if s.design == "oat"), None)
    for traj, art in _cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art, gains="frozen")
        case: dict[str, Any] = {}
        for ctrl in _ctrls(rs):
            nom = next((r for r in rs if r["controller"] == ctrl and r["nominal"]), None)
            e0 = _err2(nom)
            v: dict[str, Any] = {"err2_nominal": e0, "nominal_failed": not _ok(nom)}
            if mc is not None:
                draws = sorted(
                    (r for r in rs if r["controller"] == ctrl and r["sweep"] == mc.name),
                    key=lambda r: int(r["point"].split("[")[1].rstrip("]")),
                )
                ratio = np.array([_err2(r) / e0 if _ok(r) and math.isfinite(e0) else math.inf for r in draws])
                failed = np.array([not _ok(r) for r in draws])
                v.update(
                    draws=len(draws),
                    failure_rate=float(failed.mean()) if len(draws) else math.nan,
                    median_ratio=_q(ratio, 0.5),
                    p90_ratio=_q(ratio, 0.9),
                    median_err2=_q(np.array([_err2(r) if _ok(r) else math.inf for r in draws]), 0.5),
                    p90_err2=_q(np.array([_err2(r) if _ok(r) else math.inf for r in draws]), 0.9),
                )
                if mc.design in ("morris", "sobol") and len(draws) and math.isfinite(e0):
                    y = np.array(
                        [
                            math.log10(min(_err2(r), FAIL_ERR2)) if _ok(r) else math.log10(FAIL_ERR2)
                            for r in draws
                        ]
                    )
                    v["sensitivity"] = _salib(mc, draws, y)
            if oat is not None:
                v["oat"] = {
                    a.field: {
                        str(lvl): (
                            _err2(_one(rs, controller=ctrl, sweep=oat.name, **{a.field: lvl})) / e0
                            if math.isfinite(e0)
                            else math.nan
                        )
                        for lvl in a.values
                    }
                    for a in oat.axes
                }
            case[ctrl] = v
        numbers["cases"][f"traj{traj}/{art}"] = case
        if oat is not None:
            sec.figures.append(
                _tornado(
                    case,
                    oat,
                    figures / f"tornado_traj{traj}_{art}.png",
                    f"err2 / nominal err2, one parameter at a time, trajectory {traj}, {art}",
                )
            )
        if mc is not None and any("sensitivity" in v for v in case.values()):
            sec.figures.append(
                _sens_bars(
                    case,
                    mc,
                    figures / f"sensitivity_traj{traj}_{art}.png",
                    f"{mc.design} sensitivity of log10 err2, trajectory {traj}, {art}",
                )
            )
    sec.numbers = numbers
    names = [a.field for a in mc.axes] if mc else []
    lo, hi = mc.axes[0].bounds if mc else (math.nan, math.nan)
    n_draws = len({r["point"] for r in rows if mc and r["sweep"] == mc.name})
    sec.lines += [
        f"The true plant's {', '.join(names)} each times a factor in [{fmt(lo)}, {fmt(hi)}] while the "
        "controller keeps its belief of the nominal plant (the paper's gains, frozen). One at a "
        f"time: {', '.join(fmt(x) for x in (oat.axes[0].values if oat else ()))}; jointly: "
        f"{mc.design if mc else '-'} design, {n_draws} "
        "draws (SALib). A draw fails when half of its seeds fail; its err2 and err2 ratio count as "
        "infinite (a quantile reads 'failed' when that many draws failed). The ratio is err2 over the "
        "nominal plant's err2 for the same controller; the sensitivity index is of log10 err2 (a "
        "failed draw at the failure level). A controller that already fails at the nominal plant (C2; C1 "
        "with the rig's sensors) has no ratio.",
        "",
    ]
    for key, case in numbers["cases"].items():
        sec.lines += [
            f"**{key}**",
            "",
            "| controller | err2 nominal | failure rate | median err2 | 90th pct err2 | median ratio | "
            "90th pct ratio | most sensitive to (mu* / S_T) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for ctrl, v in case.items():
            s = v.get("sensitivity", {})
            top = max(s.items(), key=lambda kv: kv[1])[0] if s else "-"
            sec.lines.append(
                f"| {ctrl.upper()} | {fmt(v['err2_nominal'])} | {fmt(v.get('failure_rate'), 2)} | "
                f"{_inf(v.get('median_err2'))} | {_inf(v.get('p90_err2'))} | "
                f"{_inf(v.get('median_ratio'))} | {_inf(v.get('p90_ratio'))} | {top} |"
            )
        sec.lines.append("")
        sec.lines += _paper_claim(case, key)
    return sec


def _salib(sweep: Any, draws: Sequence[Row], y: np.ndarray) -> dict[str, float]:
    problem = salib_problem(sweep)
    X = np.array([[r[a.field] for a in sweep.axes] for r in draws], dtype=float)
    if sweep.design == "morris":
        from SALib.analyze import morris

        res = morris.analyze(problem, X, y, num_levels=4, print_to_console=False, seed=sweep.seed)
        return {n: float(v) for n, v in zip(problem["names"], res["mu_star"])}
    from SALib.analyze import sobol

    res = sobol.analyze(problem, y, calc_second_order=False, print_to_console=False, seed=sweep.seed)
    return {n: float(v) for n, v in zip(problem["names"], res["ST"])}


def _inf(v: Any) -> str:
    """A quantile for the table: 'failed' for +inf (half the draws or more failed)."""
    return "failed" if isinstance(v, float) and math.isinf(v) else fmt(v)


def _q(a: np.ndarray, q: float) -> float:
    """Quantile without interpolation (a failed draw is +inf and stays so)."""
    return float(np.quantile(a, q, method="inverted_cdf")) if len(a) else math.nan


def _paper_claim(case: dict[str, Any], key: str) -> list[str]:
    """'Controllers 1, 3 and 4 suffer a much higher sensitivity than SLI' (and SPB): a
    controller is more sensitive when it fails in more draws, or, failing as often, when its
    90th-percentile err2 ratio is higher."""

    def score(c: str) -> tuple[float, float]:
        v = case.get(c, {})
        return (v.get("failure_rate", math.nan), v.get("p90_ratio", math.nan))

    def more(c: str, ref: str) -> bool:
        (fa, ra), (fb, rb) = score(c), score(ref)
        return fa > fb or (fa == fb and ra > rb)

    mine = [c for c in ("c1", "c3", "c4") if c in case]
    out = []
    for ref in (c for c in ("sli", "spb") if c in case):
        parts = [
            f"{c.upper()} {'more' if more(c, ref) else 'not more'} sensitive (failure rate "
            f"{fmt(score(c)[0], 2)} vs {fmt(score(ref)[0], 2)}, 90th pct ratio {fmt(score(c)[1])} vs "
            f"{fmt(score(ref)[1])})"
            for c in mine
        ]
        out.append(f"- {key}, against {ref.upper()}: " + "; ".join(parts) + ".")
    return [*out, ""] if mine else []


def _tornado(case: dict[str, Any], sweep: Any, path: Path, title: str) -> Path:
    plt = _pyplot()
    ctrls = [c for c, v in case.items() if "oat" in v]
    n = len(ctrls)
    fig, axs = plt.subplots(
        1, n, figsize=(2.4 * n + 1, 3.6), sharey=True, constrained_layout=True, squeeze=False
    )
    names = [a.field.split(".")[-1] for a in sweep.axes]
    lo_v, hi_v = min(sweep.axes[0].values), max(sweep.axes[0].values)
    for ax, c in zip(axs[0], ctrls):
        o = case[c]["oat"]
        for i, a in enumerate(sweep.axes):
            for lvl, color in ((lo_v, "C0"), (hi_v, "C3")):
                r = o[a.field].get(str(lvl), math.nan)
                val = r if math.isfinite(r) else 1e3
                ax.barh(
                    i,
                    math.log10(max(val, 1e-3)),
                    color=color,
                    alpha=0.7 if math.isfinite(r) else 0.25,
                    hatch=None if math.isfinite(r) else "xx",
                )
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(
            c.upper() + (" (fails at the nominal plant)" if case[c].get("nominal_failed") else ""), fontsize=8
        )
        ax.set_xlabel("log10 err2 ratio")
    axs[0][0].set_yticks(range(len(names)), names)
    fig.suptitle(f"{title}\nblue: x{fmt(lo_v)}, red: x{fmt(hi_v)}; hatched = failed", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _sens_bars(case: dict[str, Any], sweep: Any, path: Path, title: str) -> Path:
    plt = _pyplot()
    ctrls = [c for c, v in case.items() if "sensitivity" in v]
    names = [a.field for a in sweep.axes]
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    w = 0.8 / max(1, len(ctrls))
    for j, c in enumerate(ctrls):
        s = case[c]["sensitivity"]
        ax.bar(np.arange(len(names)) + j * w, [s[n] for n in names], w, label=c.upper(), color=f"C{j}")
    ax.set_xticks(np.arange(len(names)) + 0.4 - w / 2, [n.split(".")[-1] for n in names])
    ax.set_ylabel("mu* (Morris)" if sweep.design == "morris" else "S_T (Sobol)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---- common -------------------------------------------------------------------------------------
def fixed_gains(spec: StudySpec, rows: Sequence[Row]) -> Section:
    """Question 5: frozen trajectory-1 gains against gains re-tuned at the same cell."""
    sec = Section()
    if spec.retune is None:
        sec.lines = [
            "This study does not re-tune: every number above is for the frozen gains "
            f"`{spec.frozen}`, so the degradation above is the answer for its points."
        ]
        return sec
    per: dict[str, Any] = {}
    for ctrl in _ctrls(rows):
        ratios, frozen_only_fail, both_fail, cells, retuned_only_fail = [], 0, 0, 0, 0
        worst = None
        for f in select(rows, controller=ctrl, gains="frozen"):
            t = _one(
                rows,
                controller=ctrl,
                gains="retuned",
                point=f["point"],
                trajectory=f["trajectory"],
                artefacts=f["artefacts"],
            )
            if t is None:
                continue
            cells += 1
            if not _ok(f) and _ok(t):
                frozen_only_fail += 1
            elif not _ok(f) and not _ok(t):
                both_fail += 1
            elif _ok(f) and not _ok(t):
                retuned_only_fail += 1
            elif _ok(f) and _ok(t) and t["err2_mean"] > 0:
                r = f["err2_mean"] / t["err2_mean"]
                ratios.append(r)
                if worst is None or r > worst[0]:
                    worst = (r, f"{f['point']} traj {f['trajectory']} {f['artefacts']}")
        a = np.array(ratios)
        per[ctrl] = {
            "cells": cells,
            "median_ratio": float(np.median(a)) if a.size else math.nan,
            "max_ratio": float(a.max()) if a.size else math.nan,
            "worst_at": worst[1] if worst else None,
            "frozen_fail_retuned_ok": frozen_only_fail,
            "retuned_fail_frozen_ok": retuned_only_fail,
            "both_fail": both_fail,
            "ratio_below_1": int((a < 1).sum()),
            "ratio_above_2": int((a > 2).sum()),
            "compared": int(a.size),
        }
    sec.numbers = per
    sec.lines = [
        "err2 of the frozen gains divided by err2 of the gains re-tuned at the same cell (point, "
        "trajectory, sensors), where both run; and the cells where only the frozen gains fail. A "
        "ratio below 1 means the small re-tuning budget did not find the frozen gains' err2 (the "
        "tuning objective also weighs inputs and chattering, and it tunes on fewer seeds than "
        "the evaluation).",
        "",
        "| controller | cells | median ratio | max ratio | worst at | ratio > 2 | ratio < 1 | frozen fail, "
        "re-tuned ok | re-tuned fail, frozen ok | both fail |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c, v in per.items():
        sec.lines.append(
            f"| {c.upper()} | {v['cells']} | {fmt(v['median_ratio'])} | {fmt(v['max_ratio'])} | "
            f"{v['worst_at'] or '-'} | {v['ratio_above_2']}/{v['compared']} | "
            f"{v['ratio_below_1']}/{v['compared']} | "
            f"{v['frozen_fail_retuned_ok']} | {v['retuned_fail_frozen_ok']} | {v['both_fail']} |"
        )
    return sec


def failure_summary(rows: Sequence[Row]) -> list[str]:
    """Counts of failed gain sets per controller (never presented as values)."""
    out = [
        "A gain set fails at a cell when half of its seeds or more diverge or end with err2 above the "
        "failure level; failed cells are marked x in the figures and tables.",
        "",
        "| controller | gains | failed / cells | failed seeds / seeds |",
        "| --- | --- | --- | --- |",
    ]
    for c in _ctrls(rows):
        for g in _gain_sets(rows):
            rs = select(rows, controller=c, gains=g)
            if rs:
                out.append(
                    f"| {c.upper()} | {g} | {sum(r['failed'] for r in rs)}/{len(rs)} | "
                    f"{sum(r['n_failed'] for r in rs)}/{sum(r['seeds'] for r in rs)} |"
                )
    return out


def what_ran(spec: StudySpec, stats: RunStats) -> list[str]:
    """Settings of the run in prose."""
    sweeps = []
    for s in spec.sweeps:
        ax = "; ".join(
            f"`{a.field}` "
            + (
                f"in [{fmt(a.bounds[0])}, {fmt(a.bounds[1])}]"
                if a.bounds
                else f"= {', '.join(fmt(v) for v in a.values)}"
            )
            + (" (relative)" if a.relative else "")
            for a in s.axes
        )
        sweeps.append(
            f"- sweep `{s.name}` ({s.design}{f', {s.draws} draws, seed {s.seed}' if s.draws else ''}): {ax}"
        )
    return [
        *sweeps,
        f"- controllers {', '.join(spec.controllers)}; "
        f"trajectories {', '.join(map(str, spec.trajectories))}; "
        f"artefact profiles {', '.join(spec.artefacts)}; base scenario overrides {spec.scenario or 'none'}",
        f"- evaluation seeds {list(spec.seeds)} for profiles with noise (seed 0 alone for deterministic "
        "ones)",
        f"- episodes of {_scenario_T(spec)[0]:g} s, metrics over {_scenario_T(spec)[1][0]:g}-"
        f"{_scenario_T(spec)[1][1]:g} s (section 10 of capri-model.md)",
        f"- gains: {_gain_text(spec)}",
        f"- nominal point (the rig): {spec.nominal}",
    ]


def _scenario_T(spec: StudySpec) -> tuple[float, tuple[float, float]]:
    sim = {k: v for k, v in spec.scenario.items() if k.startswith("sim.") or k == "window"}
    s = Scenario().replace(**sim)
    return s.sim.T, s.metric_window


REPORTS: dict[str, Callable[[StudySpec, Sequence[Row], Path], Section]] = {
    "stiffness": stiffness,
    "period": period,
    "sensors": sensors,
    "uncertainty": uncertainty,
}
"""Report kind -> answer function."""
