"""The stiffness study's answer: below which k the flexible-joint designs beat SLI by 2x in err2
(re-tuned gains where the study re-tunes), at which k they do, and where SLI fails or is
unusable. A win needs a usable run (:data:`common.RULE`); SLI failing or unusable counts as
beaten; an err2 below :data:`common.ERR2_FLOOR` counts as the floor."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from capri_gym.model.dynamics import flexible_mode
from capri_gym.model.params import PlantParams
from tuning.experiments.studies.answers.common import (
    ERR2_FLOOR,
    FLEX,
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

AXIS = "plant.k"
"""The swept field: the joint stiffness (N m/rad)."""


def flex_hz() -> Callable[[np.ndarray], np.ndarray]:
    """k (N m/rad) -> the flexible mode (Hz) of the default plant with that stiffness."""
    p = PlantParams.default()
    c = flexible_mode(p) / (2 * math.pi * math.sqrt(p.k))  # omega is proportional to sqrt(k)
    return lambda k: c * np.sqrt(np.maximum(np.asarray(k, dtype=float), 1e-12))


def reported_gains(rows: Sequence[Row]) -> str:
    """The gain set the answer reads: re-tuned where the study re-tunes, else frozen."""
    return "retuned" if "retuned" in gain_sets(rows) else "frozen"


def ranges(ks: Sequence[float], wins: Sequence[bool]) -> list[list[float]]:
    """The runs of consecutive grid points where ``wins`` holds, as [first k, last k]."""
    out: list[list[float]] = []
    for i, (k, w) in enumerate(zip(ks, wins)):
        if w and (i == 0 or not wins[i - 1]):
            out.append([k, k])
        elif w:
            out[-1][1] = k
    return out


def numbers(spec: StudySpec, rows: Sequence[Row]) -> dict[str, Any]:
    """Per (trajectory, sensors) and gain set: for each flexible-joint design the largest k
    below which it beats SLI by 2x at every grid point from the bottom, the k ranges where it
    does, the k where SLI fails or is unusable, and every controller's err2, saturation share
    and chattering (joint 2) per k."""
    f = flex_hz()
    ks = sorted({r[AXIS] for r in rows})
    out: dict[str, Any] = {"k": ks, "flexible_mode_hz": [float(f(k)) for k in ks], "cases": {}}
    for traj, art in cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        case: dict[str, Any] = {}
        for g in gain_sets(rs):
            sli = {k: one(rs, controller="sli", gains=g, **{AXIS: k}) for k in ks}
            beats: dict[str, Any] = {}
            for d in (x for x in FLEX if x in ctrls(rs)):
                wins, point_wins = [], []
                for k in ks:
                    rd = one(rs, controller=d, gains=g, **{AXIS: k})
                    wins.append(usable(rd) and (not usable(sli[k])
                                                or 2.0 * max(err2_hi(rd), ERR2_FLOOR) <= err2_lo(sli[k])))
                    point_wins.append(usable(rd) and (not usable(sli[k])
                                                      or 2.0 * max(err2(rd), ERR2_FLOOR) <= err2(sli[k])))
                below = None
                for k, w in zip(ks, wins):
                    if not w:
                        break
                    below = k
                beats[d] = {"below_k": below, "wins_at_k": [k for k, w in zip(ks, wins) if w],
                            "win_ranges": ranges(ks, wins),
                            "too_close_at_k": [k for k, w, p in zip(ks, wins, point_wins) if p and not w]}
            cell = {c: [one(rs, controller=c, gains=g, **{AXIS: k}) for k in ks] for c in ctrls(rs)}
            case[g] = {
                "beats_sli_2x": beats,
                "sli_fails_at_k": [k for k in ks if sli[k] is not None and not ok(sli[k])],
                "sli_unusable_at_k": [k for k in ks if ok(sli[k]) and not usable(sli[k])],
                "err2": {c: [err2(r) for r in v] for c, v in cell.items()},
                "usable": {c: [usable(r) for r in v] for c, v in cell.items()},
                "sat_frac2": {c: [r["sat_frac2_mean"] if ok(r) else math.nan for r in v]
                              for c, v in cell.items()},
                "chattering2": {c: [r["chattering2_mean"] if ok(r) else math.nan for r in v]
                                for c, v in cell.items()},
            }
        out["cases"][f"traj{traj}/{art}"] = case
    return out


def lines(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any]) -> list[str]:
    """The answer in Markdown: the grid, the 2x table, err2 and input per k, the headline."""
    f = flex_hz()
    ks = numbers["k"]
    gains = reported_gains(rows)
    nominal = nominal_value(spec, AXIS)
    out = [
        f"k on a log grid of {len(ks)} points from {fmt(ks[0])} to {fmt(ks[-1])} N m/rad "
        f"(flexible mode {fmt(float(f(ks[0])))}-{fmt(float(f(ks[-1])))} Hz); the rig has k = "
        f"{fmt(nominal)} N m/rad ({fmt(float(f(nominal or 50)))} Hz). "
        f"Gains: {gain_text(spec)}.",
        "",
        "Largest k below which each flexible-joint design beats SLI by 2x in err2 at every grid "
        "point (x: not even at the smallest k), the k ranges where it does (at the 95 % intervals' "
        "unfavourable ends: the design's high end against SLI's low end), with "
        f"{gains} gains, and the k where SLI fails or is unusable. A win needs a usable run "
        "(tracking and input within the worst the paper accepted, see Failures); SLI failing or "
        f"unusable counts as beaten; an err2 below the rig's measurement floor ({fmt(ERR2_FLOOR)}) counts "
        "as the floor (the rig could not tell it apart).",
        "",
    ]
    head = ("| trajectory / sensors | " + " | ".join(d.upper() for d in FLEX)
            + " | SLI fails at k | SLI unusable at k |")
    out += [head, "|" + " --- |" * (len(FLEX) + 3)]
    for key, case in numbers["cases"].items():
        c_ = case.get(gains, {})
        b = c_.get("beats_sli_2x", {})
        cells = [_beats(b[d]) if d in b else "-" for d in FLEX]
        fails = ", ".join(fmt(k) for k in c_.get("sli_fails_at_k", [])) or "nowhere"
        bad = ", ".join(fmt(k) for k in c_.get("sli_unusable_at_k", [])) or "nowhere"
        out.append(f"| {key} | " + " | ".join(cells) + f" | {fails} | {bad} |")
    out += ["", f"Tracking, err2 ({gains} gains, 1e-4 rad^2 s; x = failed, u = unusable), and input, "
            "joint 2's saturation share and chattering (% / A per sample), per k:", ""]
    for key, case in numbers["cases"].items():
        c_ = case.get(gains, {})
        rs = select(rows, gains=gains, **case_filter(key))
        e = c_.get("err2", {})
        out += [
            f"**{key}**",
            "",
            "| k (N m/rad) | f (Hz) | " + " | ".join(c.upper() for c in e) + " | "
            + " | ".join(f"{c.upper()} input" for c in e) + " |",
            "|" + " --- |" * (2 * len(e) + 2),
        ]
        for k in ks:
            cell = {c: one(rs, controller=c, **{AXIS: k}) for c in e}
            out.append(f"| {fmt(k)} | {fmt(float(f(k)))} | " + " | ".join(mark(cell[c]) for c in e) + " | "
                       + " | ".join(input_text(cell[c]) for c in e) + " |")
        out.append("")
    out += _headline(numbers, gains)
    models = rig_models(rows)

    def read(case: dict[str, Any]) -> dict[str, str]:
        b = case.get(gains, {}).get("beats_sli_2x", {})
        got = {f"{d.upper()} beats SLI by 2x at k": _ranges(v["win_ranges"]) for d, v in b.items()}
        bad = case.get(gains, {}).get("sli_fails_at_k", []) + case.get(gains, {}).get("sli_unusable_at_k", [])
        return {**got, "SLI fails or is unusable at k": ", ".join(fmt(k) for k in sorted(bad)) or "nowhere"}

    return [*out, "", *dependence_lines(per_model(numbers["cases"], models, read), models)]


def _ranges(r: Sequence[Sequence[float]]) -> str:
    return "; ".join(fmt(a) if a == b else f"{fmt(a)}-{fmt(b)}" for a, b in r) or "none"


def _beats(v: dict[str, Any]) -> str:
    """The 2x cell: the k from the bottom, then the ranges where it wins."""
    r = _ranges(v.get("win_ranges", []))
    close = v.get("too_close_at_k") or []
    return (f"{fmt(v['below_k'])} (wins at {r}"
            + (f"; too close to call at {', '.join(fmt(k) for k in close)}" if close else "") + ")")


def _headline(numbers: dict[str, Any], gains: str) -> list[str]:
    out = []
    for key, case in numbers["cases"].items():
        b = case.get(gains, {}).get("beats_sli_2x", {})
        best = (
            max((v["below_k"], d) for d, v in b.items() if v["below_k"] is not None)
            if any(v["below_k"] is not None for v in b.values())
            else None
        )
        elsewhere = [
            f"{d.upper()} at k = " + _ranges(v["win_ranges"])
            for d, v in b.items() if v["win_ranges"] and v["below_k"] is None
        ]
        fails = case.get(gains, {}).get("sli_fails_at_k", [])
        bad = case.get(gains, {}).get("sli_unusable_at_k", [])
        s = (
            f"- {key}: "
            + (
                f"{best[1].upper()} beats SLI by 2x for every k <= {fmt(best[0])} N m/rad"
                if best
                else "no flexible-joint design beats SLI by 2x from the smallest k on"
            )
            + (f" (elsewhere: {'; '.join(elsewhere)})" if elsewhere else "")
            + "; SLI "
            + (f"fails at k = {', '.join(fmt(k) for k in fails)}" if fails else "never fails")
            + (f", unusable at k = {', '.join(fmt(k) for k in bad)}" if bad else "")
            + "."
        )
        out.append(s)
    return ["Answer:", "", *out]
