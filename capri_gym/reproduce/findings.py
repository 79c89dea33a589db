"""The paper's conclusions as decision rules: the findings scorecard.

Each :class:`Finding` states one conclusion of the paper (the list of issue 6) and judges a
view (:mod:`capri_gym.reproduce.summary`: ``(controller, column) -> numbers``) plus the
transient experiment, with the thresholds of ``configs/reproduce.yaml`` (``scorecard``). A
rule returns a :class:`Verdict`: ``reproduced``, ``partly``, ``not reproduced`` or ``n/a``
(the data cannot decide, e.g. chattering from the paper's tables), the sub-claims it
checked and the numbers that decided it. Unless a rule says otherwise, a finding is
reproduced when every evaluable sub-claim holds, not reproduced when none does, and partly
otherwise. The same rules run on the paper's own Tables 1-2, which checks that they encode
what the paper claims.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.reproduce.summary import COLUMNS, View

__all__ = ["Verdict", "Finding", "FINDINGS", "scorecard", "fmt", "fmt_range", "REPRODUCED", "PARTLY",
           "NOT", "NA"]

REPRODUCED, PARTLY, NOT, NA = "reproduced", "partly", "not reproduced", "n/a"
MODEL_BASED = ("spb", "c1", "c3", "c4")
LABEL = {"pd": "PD", "sli": "SLI", "spb": "SPB", "c1": "C1", "c2": "C2", "c3": "C3", "c4": "C4"}

Thresholds = Mapping[str, float]
Transients = Mapping[str, Any]  # controller -> summary.Transient (time, err2_zero, err2_offset, failed)


@dataclass(frozen=True)
class Verdict:
    """The outcome of one rule on one data set.

    Attributes
    ----------
    status
        ``reproduced``, ``partly``, ``not reproduced`` or ``n/a``.
    numbers
        The deciding numbers, one short sentence.
    checks
        Sub-claim -> True / False / None (not evaluable).
    """

    status: str
    numbers: str
    checks: dict[str, bool | None]


@dataclass(frozen=True)
class Finding:
    """One conclusion of the paper and its decision rule.

    Attributes
    ----------
    key
        Identifier (also the key of ``suspects`` in the config).
    claim
        The paper's conclusion, in short.
    source
        Where the paper says it.
    rule
        The decision rule in words (what :attr:`judge` computes).
    judge
        ``(view, transients, thresholds) -> Verdict``.
    """

    key: str
    claim: str
    source: str
    rule: str
    judge: Callable[[View, Transients, Thresholds], Verdict]


# ---- small helpers ------------------------------------------------------------------------------
def fmt(value: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; ``x`` for None/nan (failed or missing)."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "x"
    if value == 0:
        return "0"
    text = f"{float(value):.{digits}g}"
    if "e+" in text and abs(float(text)) < 1e7:  # 1.1e+02 -> 110, 5.28e+03 -> 5280
        text = f"{float(text):.0f}"
    return text


def fmt_range(values: Sequence[float], digits: int = 2) -> str:
    """``lo-hi`` of some values (one value when they round alike)."""
    lo, hi = fmt(min(values), digits), fmt(max(values), digits)
    return lo if lo == hi else f"{lo}-{hi}"


def combine(checks: dict[str, bool | None], numbers: str) -> Verdict:
    """All evaluable sub-claims hold: reproduced; none: not reproduced; else partly."""
    known = [v for v in checks.values() if v is not None]
    if not known:
        return Verdict(NA, numbers, checks)
    status = REPRODUCED if all(known) else NOT if not any(known) else PARTLY
    return Verdict(status, numbers, checks)


def _row(view: View, controller: str, column: str) -> dict[str, Any] | None:
    return view.get((controller, column))


def _err2(row: dict[str, Any] | None) -> float:
    """err2 of a row, +inf when it failed, nan when unknown."""
    if row is None:
        return float("nan")
    if row["failed"]:
        return float("inf")
    v = row.get("err2")
    return float("nan") if v is None else float(v)


def _metric(row: dict[str, Any] | None, name: str) -> float | None:
    if row is None or row["failed"] or row.get(name) is None:
        return None
    return float(row[name])


def _controllers(view: View) -> list[str]:
    return list(dict.fromkeys(c for c, _ in view))


def _similar(a: float, b: float, th: Thresholds) -> bool:
    if not (np.isfinite(a) and np.isfinite(b)):
        return False
    return max(a, b) < th["err_floor"] or max(a, b) <= th["similar_factor"] * min(a, b)


# ---- the rules ----------------------------------------------------------------------------------
def _c2_c3(view: View, tr: Transients, th: Thresholds) -> Verdict:
    c2 = [v for (c, _), v in view.items() if c == "c2"]
    c3 = [v for (c, _), v in view.items() if c == "c3"]
    if not c2 or not c3:
        return Verdict(NA, "C2 or C3 not run", {})
    n2, n3 = sum(v["failed"] for v in c2), sum(v["failed"] for v in c3)
    t_div = [t for v in c2 for t in v.get("t_div", ())]
    when = f", diverging at {fmt_range(t_div)} s" if t_div else ""
    checks = {"C2 fails in every column": n2 == len(c2), "C3 works in every column": n3 == 0}
    return combine(checks, f"C2 failed in {n2}/{len(c2)} columns{when}; C3 in {n3}/{len(c3)}")


def _sli_invariant(view: View, tr: Transients, th: Thresholds) -> Verdict:
    if not any(c == "sli" for c, _ in view):
        return Verdict(NA, "SLI not run", {})

    def spread(c: str) -> float:
        e = [_err2(_row(view, c, col)) for col in COLUMNS if _row(view, c, col) is not None]
        e = [v for v in e if not np.isnan(v)]
        return max(e) / min(e) if e and np.all(np.isfinite(e)) and min(e) > 0 else float("inf")

    def best2(c: str) -> float:
        e = [_err2(_row(view, c, col)) for col in ("2/2", "2/1")]
        e = [v for v in e if not np.isnan(v)]
        return min(e) if e else float("nan")

    ctrls = [c for c in _controllers(view) if c != "sli"]
    s = {c: spread(c) for c in ["sli", *ctrls]}
    b = {c: best2(c) for c in ["sli", *ctrls]}
    others_b = [v for c, v in b.items() if c != "sli" and not np.isnan(v)]
    pairs = [(_err2(_row(view, "sli", f"{t}/{t}")), _err2(_row(view, "sli", f"{t}/1"))) for t in (2, 3)]
    gain_inv = all(np.isfinite(p).all() and max(p) <= th["gain_invariance"] * min(p) for p in pairs)
    smallest = np.isfinite(s["sli"]) and all(s["sli"] <= v for c, v in s.items() if c != "sli")
    checks = {
        "smallest err2 spread over the columns": bool(smallest),
        "best err2 on trajectory 2": bool(np.isfinite(b["sli"]) and all(b["sli"] <= v for v in others_b)),
        "err2 insensitive to the gain change (traj 2, 3)": bool(gain_inv),
    }
    spreads = ", ".join(f"{LABEL[c]} {fmt(v, 2)}" for c, v in s.items() if np.isfinite(v))
    failing = [LABEL[c] for c, v in s.items() if not np.isfinite(v)]
    best = min(((v, c) for c, v in b.items() if c != "sli" and not np.isnan(v)), default=(np.nan, "-"))
    numbers = (f"err2 max/min over the columns: {spreads}"
               + (f" ({', '.join(failing)} fail a column)" if failing else "")
               + f"; best traj-2 err2 SLI {fmt(b['sli'])} vs {LABEL.get(best[1], '-')} {fmt(best[0])}"
               + "; SLI re-tuned/traj-1 gains: " + ", ".join(f"{fmt(a)}/{fmt(c)}" for a, c in pairs))
    return combine(checks, numbers)


def _c1_traj3(view: View, tr: Transients, th: Thresholds) -> Verdict:
    own, g1 = _row(view, "c1", "3/3"), _row(view, "c1", "3/1")
    if own is None or g1 is None:
        return Verdict(NA, "C1 on trajectory 3 not run", {})
    checks = {"fails with trajectory-1 gains": bool(g1["failed"]),
              "works with its own gains": not own["failed"]}
    e_own, e_g1 = _err2(own), _err2(g1)
    numbers = f"C1 err2 on trajectory 3: own gains {fmt(e_own)}, trajectory-1 gains {fmt(e_g1)}"
    if g1["failed"] and not own["failed"]:
        return Verdict(REPRODUCED, numbers, checks)
    worse = np.isfinite(e_g1) and (not np.isfinite(e_own) or e_g1 >= th["c1_worse_factor"] * e_own)
    status = PARTLY if g1["failed"] or worse else NOT
    return Verdict(status, numbers + (f" (>= {fmt(th['c1_worse_factor'])}x worse)" if worse else ""), checks)


def _pd_poor(view: View, tr: Transients, th: Thresholds) -> Verdict:
    rows = {t: _row(view, "pd", f"{t}/{t}") for t in (1, 2, 3)}
    if any(r is None for r in rows.values()):
        return Verdict(NA, "PD not run on every trajectory", {})
    e = {t: _err2(r) for t, r in rows.items()}
    med = {}
    for t in (1, 2, 3):
        others = [_err2(_row(view, c, f"{t}/{t}")) for c in _controllers(view) if c != "pd"]
        others = [v for v in others if np.isfinite(v)]
        med[t] = float(np.median(others)) if others else float("nan")
    poor = {t: bool(not np.isfinite(e[t]) or e[t] > th["poor_factor"] * med[t]) for t in (1, 2)}
    checks = {
        "stable on every trajectory": not any(r["failed"] for r in rows.values()),
        "poor on trajectories 1 and 2": poor[1] and poor[2],
        "better on trajectory 3": bool(np.isfinite(e[3]) and e[3] < min(e[1], e[2])),
    }
    numbers = (f"PD err2 {fmt(e[1])} / {fmt(e[2])} / {fmt(e[3])} (traj 1/2/3, re-tuned gains) vs the "
               f"others' median {fmt(med[1])} / {fmt(med[2])} / {fmt(med[3])}")
    return combine(checks, numbers)


def _spb_traj2(view: View, tr: Transients, th: Thresholds) -> Verdict:
    t1, t2 = _row(view, "spb", "1/1"), _row(view, "spb", "2/2")
    if t1 is None or t2 is None or t1["failed"]:
        return Verdict(NA, "SPB on trajectory 1 or 2 missing or failed on trajectory 1", {})
    ratio = _err2(t2) / _err2(t1)
    others = [_err2(_row(view, c, "2/2")) for c in _controllers(view) if c != "spb"]
    others = [v for v in others if np.isfinite(v)]
    worst = bool(not np.isfinite(_err2(t2)) or all(_err2(t2) >= v for v in others))
    checks = {f"err2(traj 2) >= {fmt(th['spb_ratio'])} x err2(traj 1)": bool(ratio >= th["spb_ratio"]),
              "worst err2 on trajectory 2": worst}
    numbers = (f"SPB err2 {fmt(_err2(t1))} (traj 1) -> {fmt(_err2(t2))} (traj 2), ratio {fmt(ratio, 2)}; "
               f"largest of the others on traj 2 {fmt(max(others, default=np.nan))}")
    if ratio >= th["spb_ratio"] and worst:
        return Verdict(REPRODUCED, numbers, checks)
    return Verdict(PARTLY if worst or ratio >= th["spb_ratio_partly"] else NOT, numbers, checks)


def _c3_c4(view: View, tr: Transients, th: Thresholds) -> Verdict:
    rows = {(c, t): _row(view, c, f"{t}/{t}") for c in ("c3", "c4") for t in (1, 3)}
    if any(r is None for r in rows.values()):
        return Verdict(NA, "C3 or C4 not run on trajectories 1 and 3", {})
    checks: dict[str, bool | None] = {}
    for t in (1, 3):
        e3, e4 = _err2(rows[("c3", t)]), _err2(rows[("c4", t)])
        checks[f"err2 similar on trajectory {t}"] = _similar(e3, e4, th)
    t3, t4 = tr.get("c3"), tr.get("c4")
    checks["transients similar"] = (None if t3 is None or t4 is None else
                                    bool(abs(t3.time - t4.time) <= th["similar_transient_s"]))
    r3, r4 = _metric(rows[("c3", 1)], "ic_rms2"), _metric(rows[("c4", 1)], "ic_rms2")
    checks["Ic2 RMS similar on trajectory 1"] = (None if r3 is None or r4 is None else
                                                 bool(abs(r3 - r4) <= th["similar_input"] * max(r3, r4)))
    chat = {}
    for t in (1, 3):
        c3, c4 = _metric(rows[("c3", t)], "chattering2"), _metric(rows[("c4", t)], "chattering2")
        chat[t] = (c3, c4)
        checks[f"C4 chatters less on trajectory {t}"] = (None if c3 is None or c4 is None else
                                                         bool(c4 < (1 - th["less_margin"]) * c3))
    numbers = "err2 C3/C4: " + ", ".join(
        f"traj {t} {fmt(_err2(rows[('c3', t)]))}/{fmt(_err2(rows[('c4', t)]))}" for t in (1, 3))
    if t3 is not None and t4 is not None:
        numbers += f"; transients {fmt(t3.time, 2)}/{fmt(t4.time, 2)} s"
    if r3 is not None and r4 is not None:
        numbers += f"; Ic2 RMS {fmt(r3)}/{fmt(r4)} A"
    if all(v is not None for pair in chat.values() for v in pair):
        numbers += "; chattering Ic2 " + ", ".join(
            f"traj {t} {fmt(a)}/{fmt(b)}" for t, (a, b) in chat.items())
    return combine(checks, numbers)


def _inputs(view: View, tr: Transients, th: Thresholds) -> Verdict:
    counts = {"chattering2": [0, 0], "ic_peak2": [0, 0]}
    detail = []
    for t in (1, 3):
        for metric, count in counts.items():
            ref = [_metric(_row(view, c, f"{t}/{t}"), metric) for c in ("pd", "sli")]
            ref = [v for v in ref if v is not None]
            if not ref:
                continue
            for m in MODEL_BASED:
                v = _metric(_row(view, m, f"{t}/{t}"), metric)
                if v is not None:
                    count[0] += v > max(ref)
                    count[1] += 1
            if metric == "chattering2":
                mb = [(v, m) for m in MODEL_BASED
                      if (v := _metric(_row(view, m, f"{t}/{t}"), metric)) is not None]
                if mb:
                    v, m = min(mb)
                    detail.append(f"traj {t}: lowest {LABEL[m]} {fmt(v)} vs PD/SLI max {fmt(max(ref))}")
    (c_ok, c_n), (p_ok, p_n) = counts["chattering2"], counts["ic_peak2"]
    if c_n + p_n == 0:
        return Verdict(NA, "no input metrics (the paper's tables hold errors only)",
                       {"chatter more": None, "larger inputs": None})
    checks = {"chatter more": c_ok == c_n if c_n else None, "larger inputs": p_ok == p_n if p_n else None}
    numbers = (f"SPB, C1, C3, C4 above max(PD, SLI) on trajectories 1 and 3: chattering Ic2 {c_ok}/{c_n}, "
               f"peak Ic2 {p_ok}/{p_n} relations" + (f" ({'; '.join(detail)} A/sample)" if detail else ""))
    held, total = c_ok + p_ok, c_n + p_n
    status = REPRODUCED if held == total else PARTLY if 2 * held >= total else NOT
    return Verdict(status, numbers, checks)


def _transients(view: View, tr: Transients, th: Thresholds) -> Verdict:
    if not tr:
        return Verdict(NA, "no transient runs (the paper shows them in figures only)", {})
    lo, hi = th["transient_s"] / th["transient_factor"], th["transient_s"] * th["transient_factor"]
    about = all(not v.failed and lo <= v.time <= hi for v in tr.values())

    def same(v: Any) -> bool:
        a, b = v.err2_zero, v.err2_offset
        if v.failed or not (np.isfinite(a) and np.isfinite(b)):
            return False
        return max(a, b) < th["err_floor"] or abs(a - b) <= th["transient_err2"] * max(a, b)

    n_same = sum(same(v) for v in tr.values())
    checks = {f"every transient within {fmt(lo, 2)}-{fmt(hi, 2)} s": about,
              "err2 unchanged by the initial offset": n_same == len(tr)}
    numbers = (", ".join(f"{LABEL[c]} {'x' if v.failed else fmt(v.time, 2)}" for c, v in tr.items())
               + " s; err2 within "
               f"{fmt(100 * th['transient_err2'], 2)} % of the zero-state run: {n_same}/{len(tr)}")
    return combine(checks, numbers)


FINDINGS: tuple[Finding, ...] = (
    Finding("c2_c3", "C2 cannot be stabilised; C3 (the modified backstepping) can", "4.2",
            "C2 fails (diverges, or err2 > 1e4) in every column and C3 in none", _c2_c3),
    Finding("sli_invariant", "SLI has the most invariant performance across trajectories and the best "
            "err2 on trajectory 2", "4.1",
            "SLI has the smallest max/min of err2 over the five columns among controllers that never fail, "
            "the lowest err2 on trajectory 2 (best of its two columns vs every other's best), and err2 with "
            "re-tuned and trajectory-1 gains within gain_invariance on trajectories 2 and 3", _sli_invariant),
    Finding("c1_traj3", "C1 with its trajectory-1 gains is unstable on trajectory 3", "Table 2",
            "reproduced: column 3/1 fails and 3/3 does not; partly: 3/1 at least c1_worse_factor x worse "
            "than 3/3, or both fail", _c1_traj3),
    Finding("pd_poor", "PD is stable in all cases but poor on trajectories 1 and 2, much better on 3", "4.3",
            "no re-tuned PD column fails; PD's err2 on trajectories 1 and 2 exceeds poor_factor x the median "
            "of the other controllers; its err2 on trajectory 3 is below those on 1 and 2", _pd_poor),
    Finding("spb_traj2", "SPB behaves very poorly on trajectory 2", "4.1",
            "reproduced: SPB's err2 on trajectory 2 is >= spb_ratio x its trajectory-1 value and the largest "
            "on trajectory 2; partly: one of the two, or a ratio >= spb_ratio_partly", _spb_traj2),
    Finding("c3_c4", "C3 and C4 behave similarly; C4's Ic2 chatters slightly less", "4.6",
            "err2 within similar_factor on trajectories 1 and 3 (or both below err_floor), transients within "
            "similar_transient_s, Ic2 RMS within similar_input, C4's chattering below (1 - less_margin) x "
            "C3's on trajectories 1 and 3", _c3_c4),
    Finding("inputs", "The flexible-joint controllers (SPB, C1, C3, C4) have larger inputs and chatter "
            "more than PD and SLI", "4.5, 4.8",
            "for SPB, C1, C3, C4 on trajectories 1 and 3 (re-tuned gains): chattering of Ic2 and peak |Ic2| "
            "above the larger of PD's and SLI's; reproduced if every relation holds, partly if half do",
            _inputs),
    Finding("transients", "From p12(0) = p22(0) = 0.4 rad the transient lasts about 0.5 s for every "
            "controller, and err2 is unchanged", "4.7",
            "every transient time (|e12 offset - e12 zero| stays below the tolerance) within a factor "
            "transient_factor of transient_s, and err2 within transient_err2 of the zero-state run",
            _transients),
)
"""The conclusions listed in issue 6, in its order."""


def scorecard(view: View, transients: Transients, thresholds: Thresholds) -> list[tuple[Finding, Verdict]]:
    """Judge every finding on one data set."""
    return [(f, f.judge(view, transients, thresholds)) for f in FINDINGS]
