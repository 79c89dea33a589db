"""The sensors study's answer: by what factor each controller's Ic2 chattering drops with better
sensors, and whether C1 and C3 become competitive with PD and SLI (usable runs only,
:data:`common.RULE`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from tuning.experiments.studies.answers.common import (
    cases,
    ctrls,
    dependence_lines,
    err2,
    err2_hi,
    err2_lo,
    gain_sets,
    gain_text,
    ok,
    per_model,
    rig_models,
    usable,
    why_unusable,
)
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt, select


def axes(spec: StudySpec) -> list[tuple[str, Any]]:
    """(sweep name, axis) of every swept field."""
    return [(s.name, a) for s in spec.sweeps for a in s.axes]


def setting(r: Row, axes: Sequence[tuple[str, Any]]) -> str:
    """The sensor setting of a row in words (``label=value`` of its sweep's fields)."""
    return ", ".join(
        f"{a.label}={r[a.field]}" for s, a in axes if s == r["sweep"] and r.get(a.field) is not None
    )


def numbers(spec: StudySpec, rows: Sequence[Row]) -> dict[str, Any]:
    """Per (trajectory, sensors), gain set and controller: the rig chain's chattering and err2,
    and at every other setting the factor by which the chattering drops, with err2, the
    saturation share and whether the run is usable there; the largest drop among usable runs."""
    base = [r for r in rows if r["nominal"]]
    ax = axes(spec)
    out: dict[str, Any] = {"cases": {}}
    for traj, art in cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        case: dict[str, Any] = {}
        for g in gain_sets(rs):
            per: dict[str, Any] = {}
            for ctrl in ctrls(rs):
                b = next((r for r in base if r["controller"] == ctrl and r["gains"] == g
                          and r["trajectory"] == traj and r["artefacts"] == art), None)
                pts = []
                for r in select(rs, controller=ctrl, gains=g):
                    if r["nominal"]:
                        continue
                    ch0 = b["chattering2_mean"] if ok(b) else math.nan
                    factor = ch0 / r["chattering2_mean"] if ok(r) and r["chattering2_mean"] > 0 else math.nan
                    pts.append({"point": r["point"], "setting": setting(r, ax), "factor": factor,
                                "err2": err2(r), "err2_lo": err2_lo(r), "err2_hi": err2_hi(r),
                                "chattering2": r["chattering2_mean"] if ok(r) else math.nan,
                                "sat_frac2": r["sat_frac2_mean"] if ok(r) else math.nan,
                                "usable": usable(r), "unusable_because": why_unusable(r)})
                fin = [p for p in pts if math.isfinite(p["factor"]) and p["usable"]]
                per[ctrl] = {
                    "baseline_chattering2": b["chattering2_mean"] if ok(b) else math.nan,
                    "baseline_err2": err2(b),
                    "baseline_usable": usable(b),
                    "points": pts,
                    "best": max(fin, key=lambda p: p["factor"]) if fin else None,
                }
            case[g] = per
        out["cases"][f"traj{traj}/{art}"] = case
    return out


def lines(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any]) -> list[str]:
    """The answer in Markdown: per case and gain set the chattering table and the C1/C3 verdicts."""
    out = [
        "Sensor changes against the rig's chain (potentiometer 1.5 mrad RMS on p12, 50 Hz "
        "p12' estimate, clipping tachometers): an incremental encoder on p12 (x4 quadrature, no "
        "noise), other cut-offs of the p12' estimate, tachometers without clipping, and all "
        f"three at once. Gains: {gain_text(spec)}. A model-based p12' observer is not in this "
        "study (it needs a new stage in the compiled core).",
        "",
    ]
    for key, case in numbers["cases"].items():
        for g, per in case.items():
            what = ("the same paper gains, so only the sensors change" if g == "frozen"
                    else "gains re-tuned for each sensor chain")
            out += [
                f"**{key}, {g} gains** ({what}): Ic2 chattering (A/sample) and err2 (1e-4 rad^2 s) with "
                "the rig's chain and with all three changes, the factor by which the chattering drops, "
                "and the largest drop over every setting where the run is usable (u: unusable, x: failed)",
                "",
                "| controller | chattering (rig) | err2 (rig) | chattering (all three) | drop (all three) | "
                "err2 (all three) | largest drop | at | err2 there |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            ]
            for ctrl, v in per.items():
                b = v["best"]
                c = _combined(v)
                out.append(
                    f"| {ctrl.upper()} | {fmt(v['baseline_chattering2'])} | "
                    f"{_u(v['baseline_err2'], v['baseline_usable'])} | "
                    f"{fmt(c['chattering2']) if c else '-'} | {fmt(c['factor']) if c else '-'} | "
                    f"{_u(c['err2'], c['usable']) if c else '-'} | "
                    f"{fmt(b['factor']) if b else 'x'} | {b['setting'] if b else '-'} | "
                    f"{fmt(b['err2']) if b else 'x'} |"
                )
            out.append("")
            out += _competitive(per, f"{key}, {g} gains")
    models = rig_models(rows)

    def read(case: dict[str, Any]) -> dict[str, str]:
        got = {}
        for g, per in case.items():
            comb = {c: _combined(v) for c, v in per.items()}
            for c in ("c1", "c3"):
                if comb.get(c):
                    got[f"{c.upper()} competitive with all three changes ({g})"] = \
                        _verdict(comb[c], _best_ref(comb))
        return got

    return [*out, *dependence_lines(per_model(numbers["cases"], models, read), models)]


def _u(e: float, good: bool) -> str:
    """err2 with ``u`` when the run is unusable (``x`` when it failed)."""
    return fmt(e) + ("" if good or not math.isfinite(e) else " u")


def _combined(v: dict[str, Any]) -> dict[str, Any] | None:
    """The point with all three sensor changes at once."""
    return next((p for p in v["points"] if p["point"].startswith("combined")), None)


def _best_ref(comb: dict[str, Any]) -> float:
    """The lower interval end of the better usable of PD and SLI at the combined point."""
    ref = [comb[c].get("err2_lo", comb[c]["err2"]) for c in ("pd", "sli")
           if comb.get(c) and comb[c]["usable"]]
    return min(ref) if ref else math.nan


def _verdict(p: dict[str, Any], best_ref: float) -> str:
    """C1 or C3 at the combined point: competitive when usable with its interval's high end
    within 2x of the better of PD and SLI."""
    e = p["err2"]
    if p["usable"] and (not math.isfinite(best_ref) or p.get("err2_hi", e) <= 2 * best_ref):
        return "competitive"
    return "not competitive" + (f" (unusable: {', '.join(p['unusable_because'])})"
                                if math.isfinite(e) and not p["usable"] else "")


def _competitive(per: dict[str, Any], key: str) -> list[str]:
    """C1 and C3 at the combined point against the better of PD and SLI there."""
    out = []
    comb = {c: _combined(v) for c, v in per.items()}
    if not any(comb.values()):
        return out
    best_ref = _best_ref(comb)
    for c in ("c1", "c3"):
        p = comb.get(c)
        if p is None:
            continue
        e = p["err2"]
        verdict = _verdict(p, best_ref)
        out.append(
            f"- {key}, all three sensor changes: {c.upper()} err2 {fmt(e)} against the best usable of "
            f"PD/SLI {fmt(best_ref)}: {verdict} (rule: a usable run whose err2 interval's high end is within "
            "2x of the better low end of PD and SLI); "
            + (
                f"chattering down {fmt(p['factor'])}x."
                if math.isfinite(p["factor"])
                else "with the rig's chain it fails, here it runs."
            )
        )
    return out + [""]
