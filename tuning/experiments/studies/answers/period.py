"""The period study's answer: the largest control period keeping err2 within 2x of its 1 ms
value with a usable run (:data:`common.RULE`), per controller, and whether C2 is stabilised at
the shortest period."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from tuning.experiments.studies.answers.common import (
    ERR2_FLOOR,
    case_filter,
    cases,
    ctrls,
    dependence_lines,
    err2,
    err2_hi,
    err2_lo,
    gain_sets,
    gain_text,
    input_text,
    mark,
    nominal_value,
    ok,
    one,
    per_model,
    rig_models,
    usable,
)
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt, select


def axis(spec: StudySpec) -> str:
    """The swept field (the control period, s)."""
    return next(a.field for s in spec.sweeps for a in s.axes)


def nominal_period(spec: StudySpec) -> float:
    """The rig's control period (s)."""
    return float(nominal_value(spec, axis(spec)) or 1e-3)


def numbers(spec: StudySpec, rows: Sequence[Row]) -> dict[str, Any]:
    """Per (trajectory, sensors), gain set and controller: err2 at the rig's period, the largest
    period from it up within 2x of that err2 (usable runs; at the 95 % intervals' unfavourable
    ends, the period's high end against the rig period's low end; an err2 below the
    measurement floor counts as the floor), the periods where it is usable and where it runs, err2, input and
    failures per period."""
    field = axis(spec)
    nominal = nominal_period(spec)
    Ts = sorted({r[field] for r in rows})
    out: dict[str, Any] = {"Ts_s": Ts, "cases": {}}
    for traj, art in cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        case: dict[str, Any] = {}
        for g in gain_sets(rs):
            per: dict[str, Any] = {}
            for ctrl in ctrls(rs):
                e = {t: one(rs, controller=ctrl, gains=g, **{field: t}) for t in Ts}
                ref = e.get(nominal)
                largest = None
                if usable(ref):
                    largest = nominal  # the rig's period is within 2x of itself
                    for t in (t for t in Ts if t > nominal):
                        if not (usable(e[t]) and err2_hi(e[t]) <= 2.0 * max(err2_lo(ref), ERR2_FLOOR)):
                            break
                        largest = t
                per[ctrl] = {
                    "err2_at_nominal": err2(ref),
                    "largest_within_2x_s": largest,
                    "works_at_s": [t for t in Ts if usable(e[t])],
                    "usable": [usable(e[t]) for t in Ts],
                    "runs_at_s": [t for t in Ts if ok(e[t])],
                    "err2": [err2(e[t]) for t in Ts],
                    "sat_frac2": [e[t]["sat_frac2_mean"] if ok(e[t]) else math.nan for t in Ts],
                    "chattering2": [e[t]["chattering2_mean"] if ok(e[t]) else math.nan for t in Ts],
                    "n_failed": [None if e[t] is None else e[t]["n_failed"] for t in Ts],
                    "seeds": [None if e[t] is None else e[t]["seeds"] for t in Ts],
                }
            case[g] = per
        out["cases"][f"traj{traj}/{art}"] = case
    return out


def lines(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any]) -> list[str]:
    """The answer in Markdown: err2 per period and the largest period, then the headline."""
    nominal = nominal_period(spec)
    Ts = numbers["Ts_s"]
    gains = "retuned" if "retuned" in gain_sets(rows) else "frozen"
    out = [
        f"Control periods {', '.join(fmt(t * 1e3) for t in Ts)} ms (RK4 substeps of at most "
        f"0.5 ms); the rig runs at {fmt(nominal * 1e3)} ms. Gains: {gain_text(spec)}.",
        "",
    ]
    for key, case in numbers["cases"].items():
        out += [
            f"**{key}** ({gains} gains): err2 (1e-4 rad^2 s; x = failed, u = unusable) and the "
            f"largest period keeping a usable err2 within 2x of the {fmt(nominal * 1e3)} ms value (at the "
            "intervals' unfavourable ends); then "
            "joint 2's input (saturation share % / chattering A per sample)",
            "",
            "| controller | " + " | ".join(f"{fmt(t * 1e3)} ms" for t in Ts) + " | largest (ms) |",
            "|" + " --- |" * (len(Ts) + 2),
        ]
        rs = select(rows, gains=gains, **case_filter(key))
        field = axis(spec)
        for ctrl, v in case.get(gains, {}).items():
            lg = v["largest_within_2x_s"]
            cells = [mark(one(rs, controller=ctrl, **{field: t})) for t in Ts]
            largest = fmt(None if lg is None else lg * 1e3)
            out.append(f"| {ctrl.upper()} | " + " | ".join(cells) + f" | {largest} |")
        out += ["", "| input | " + " | ".join(f"{fmt(t * 1e3)} ms" for t in Ts) + " |",
                "|" + " --- |" * (len(Ts) + 1)]
        for ctrl in case.get(gains, {}):
            out.append(f"| {ctrl.upper()} | "
                       + " | ".join(input_text(one(rs, controller=ctrl, **{field: t})) for t in Ts) + " |")
        out.append("")
    out += ["Answer:", ""]
    for key, case in numbers["cases"].items():
        per = case.get(gains, {})
        out.append(f"- {key}: largest period within 2x: " + "; ".join(
            _largest(ctrl, v, nominal) for ctrl, v in per.items()) + ".")
        c2 = per.get("c2")
        if c2 is not None:
            out.append(
                f"  C2 at {fmt(Ts[0] * 1e3)} ms: "
                + (
                    f"stabilised, err2 {fmt(c2['err2'][0])}"
                    + ("" if c2["usable"][0] else
                       f", but unusable (joint 2 saturated {fmt(100 * c2['sat_frac2'][0], 2)} % of the "
                       "periods, "
                       f"chattering {fmt(c2['chattering2'][0], 2)} A per sample)")
                    if math.isfinite(c2["err2"][0])
                    else f"not stabilised ({c2['n_failed'][0]}/{c2['seeds'][0]} seeds failed)"
                )
                + "."
            )
    return out + _model_lines(rows, numbers, gains, nominal)


def _model_lines(rows: Sequence[Row], numbers: dict[str, Any], gains: str, nominal: float) -> list[str]:
    models = rig_models(rows)

    def read(case: dict[str, Any]) -> dict[str, str]:
        return {f"{c.upper()}: largest period within 2x": _largest(c, v, nominal).split(" ", 1)[1]
                for c, v in case.get(gains, {}).items()}

    return ["", *dependence_lines(per_model(numbers["cases"], models, read), models)]


def _largest(ctrl: str, v: dict[str, Any], nominal: float) -> str:
    lg = v["largest_within_2x_s"]
    if lg is not None:
        return f"{ctrl.upper()} {fmt(lg * 1e3)} ms"
    works = v["works_at_s"]
    runs = v.get("runs_at_s", works)
    if works:
        return (f"{ctrl.upper()} usable at {', '.join(fmt(t * 1e3) for t in works)} ms but not at the rig's "
                f"{fmt(nominal * 1e3)} ms")
    if runs:
        return f"{ctrl.upper()} runs at {', '.join(fmt(t * 1e3) for t in runs)} ms but is usable at no period"
    return f"{ctrl.upper()} fails at every period"
