"""The uncertainty study's answer: failure rate, err2 degradation and the most sensitive plant
parameter (SALib Morris or Sobol) per controller, with the paper's gains frozen."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from capri_gym.metrics import FAIL_ERR2
from tuning.experiments.studies.answers.common import (
    ERR2_FLOOR,
    cases,
    ctrls,
    dependence_lines,
    err2,
    ok,
    one,
    per_model,
    rig_models,
    usable,
)
from tuning.experiments.studies.spec import StudySpec, salib_problem
from tuning.experiments.studies.table import Row, fmt, select


def sweeps(spec: StudySpec) -> tuple[Any, Any]:
    """(the joint sweep: Morris, Sobol or random draws; the one-at-a-time sweep), either None."""
    mc = next((s for s in spec.sweeps if s.design in ("morris", "sobol", "random")), None)
    oat = next((s for s in spec.sweeps if s.design == "oat"), None)
    return mc, oat


def scenarios(spec: StudySpec) -> list[Any]:
    """The sweeps that are scenarios of their own (a grid that is neither the nominal point, the
    joint draws nor one at a time: the 1:50 reading of J22)."""
    mc, oat = sweeps(spec)
    return [s for s in spec.sweeps if s is not mc and s is not oat and s.name != "nominal"]


def numbers(spec: StudySpec, rows: Sequence[Row]) -> dict[str, Any]:
    """Per (trajectory, sensors) and controller, frozen gains: err2 at the nominal plant; over the
    joint draws the failure rate, median and 90th-percentile err2 and err2 ratio, and the
    sensitivity index of each parameter; one at a time, the err2 ratio at every level."""
    mc, oat = sweeps(spec)
    out: dict[str, Any] = {"cases": {}}
    for traj, art in cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art, gains="frozen")
        case: dict[str, Any] = {}
        for ctrl in ctrls(rs):
            nom = next((r for r in rs if r["controller"] == ctrl and r["nominal"]), None)
            e0 = err2(nom)
            v: dict[str, Any] = {"err2_nominal": e0, "nominal_failed": not ok(nom),
                                 "nominal_usable": usable(nom), "nominal_above_floor": bool(e0 > ERR2_FLOOR)}
            e0 = e0 if e0 > ERR2_FLOOR else math.nan  # no ratio to an error the rig cannot resolve
            if mc is not None:
                v.update(_draws(mc, [r for r in rs if r["controller"] == ctrl and r["sweep"] == mc.name], e0))
            if oat is not None:
                v["oat"] = {
                    a.field: {
                        str(lvl): (err2(one(rs, controller=ctrl, sweep=oat.name, **{a.field: lvl})) / e0
                                   if math.isfinite(e0) else math.nan)
                        for lvl in a.values
                    }
                    for a in oat.axes
                }
            for sc in scenarios(spec):
                v.setdefault("scenarios", {})[sc.name] = [
                    _scenario_point(one(rs, controller=ctrl, sweep=sc.name, **pt), e0, pt)
                    for pt in _points(spec, sc)]
            case[ctrl] = v
        out["cases"][f"traj{traj}/{art}"] = case
    return out


def _points(spec: StudySpec, sweep: Any) -> list[dict[str, Any]]:
    """The sweep's points as the study ran them ({axis field: value})."""
    return [p.values for p in spec.points() if p.sweep == sweep.name]


def _scenario_point(row: Row | None, e0: float, point: dict[str, Any]) -> dict[str, Any]:
    """err2 of one scenario point, failed/usable, and its ratio to the nominal err2."""
    e = err2(row)
    return {"point": dict(point), "err2": e, "failed": not ok(row), "usable": usable(row),
            "ratio": e / e0 if ok(row) and math.isfinite(e0) else math.nan}


def _draws(mc: Any, rows: Sequence[Row], e0: float) -> dict[str, Any]:
    """Statistics of one controller's joint draws (a failed draw counts as +inf)."""
    draws = sorted(rows, key=lambda r: int(r["point"].split("[")[1].rstrip("]")))
    ratio = np.array([(err2(r) / e0 if ok(r) else math.inf) if math.isfinite(e0) else math.nan
                      for r in draws])
    failed = np.array([not ok(r) for r in draws])
    not_usable = np.array([not usable(r) for r in draws])
    values = np.array([err2(r) if ok(r) else math.inf for r in draws])
    v: dict[str, Any] = {
        "draws": len(draws),
        "failure_rate": float(failed.mean()) if len(draws) else math.nan,
        "not_usable_rate": float(not_usable.mean()) if len(draws) else math.nan,
        "median_ratio": quantile(ratio, 0.5),
        "p90_ratio": quantile(ratio, 0.9),
        "median_err2": quantile(values, 0.5),
        "p90_err2": quantile(values, 0.9),
    }
    if mc.design in ("morris", "sobol") and len(draws):
        y = np.array([math.log10(min(err2(r), FAIL_ERR2)) if ok(r) else math.log10(FAIL_ERR2)
                      for r in draws])
        v["sensitivity"], v["sensitivity_conf"], first = _salib(mc, draws, y)
        if first:
            v["first_order"], v["first_order_conf"] = first
        if mc.design == "sobol":
            v["sample_size"] = _sample_size(mc, draws, y)
    return v


def _sample_size(mc: Any, draws: Sequence[Row], y: np.ndarray) -> dict[str, Any]:
    """How the S_T intervals shrink with the base sample N: the indices on the first N/4, N/2
    and all N base samples (a prefix of a Saltelli sample is the Saltelli sample of that size:
    the Sobol sequence's first points), and the N at which the most sensitive parameter's
    interval would clear the runner-up's if the half-widths keep shrinking as 1/sqrt(N)
    (``n_separate``; ``None`` when the two indices are equal or already separated)."""
    block = len(mc.axes) + 2
    n_base = len(draws) // block
    sizes = sorted({max(2, n_base // 4), max(2, n_base // 2), n_base})
    steps = []
    for n in sizes:
        s, c, _ = _salib(mc, draws[:n * block], y[:n * block])
        top, second, gap, widths = _top_two(s, c)
        steps.append({"n": n, "top": top, "second": second, "max_conf": max(c.values()), "gap": gap,
                      "widths": widths})
    last = steps[-1]
    separated = last["gap"] > 0 and last["widths"] < last["gap"]
    need = None
    if last["gap"] > 0 and not separated:
        need = int(math.ceil(n_base * (last["widths"] / last["gap"]) ** 2))
    return {"steps": steps, "n_base": n_base, "n_separate": need, "separated": bool(separated)}


def _top_two(s: dict[str, float], c: dict[str, float]) -> tuple[str, str | None, float, float]:
    """The most sensitive parameter, the runner-up, the gap between their indices and the sum
    of their half-widths (the two intervals are apart when the gap is larger)."""
    ranked = sorted(s, key=lambda k: s[k], reverse=True)
    first = ranked[0]
    second = ranked[1] if len(ranked) > 1 else None
    if second is None:
        return first, None, s[first], c.get(first, 0.0)
    return first, second, s[first] - s[second], c.get(first, 0.0) + c.get(second, 0.0)


def _salib(sweep: Any, draws: Sequence[Row], y: np.ndarray) -> tuple[dict[str, float], dict[str, float], Any]:
    """Each parameter's index and the half-width of its 95 % confidence interval (SALib's
    bootstrap): Morris mu* and mu*_conf, or Sobol's total index S_T and S_T_conf; the third
    item is Sobol's first-order indices and their half-widths (``None`` for Morris)."""
    problem = salib_problem(sweep)
    if np.ptp(y) == 0.0:  # every draw the same (a controller that always fails): no index to form
        zeros = {n: 0.0 for n in problem["names"]}
        return zeros, dict(zeros), ((dict(zeros), dict(zeros)) if sweep.design == "sobol" else None)
    X = np.array([[r[a.field] for a in sweep.axes] for r in draws], dtype=float)
    if sweep.design == "morris":
        from SALib.analyze import morris

        res = morris.analyze(problem, X, y, num_levels=4, print_to_console=False, seed=sweep.seed)
        index, conf, first = res["mu_star"], res["mu_star_conf"], None
    else:
        from SALib.analyze import sobol

        # SALib's sobol.analyze resamples from the global RNG when seed is 0 (``if seed:``): a
        # seed of sweep.seed + 1 keeps the intervals the same on every recomputation.
        res = sobol.analyze(problem, y, calc_second_order=False, print_to_console=False, seed=sweep.seed + 1)
        index, conf = res["ST"], res["ST_conf"]
        first = ({n: float(v) for n, v in zip(problem["names"], res["S1"])},
                 {n: float(c) for n, c in zip(problem["names"], res["S1_conf"])})
    names = problem["names"]
    return ({n: float(v) for n, v in zip(names, index)}, {n: float(c) for n, c in zip(names, conf)}, first)


def _top(v: dict[str, Any]) -> str:
    """The most sensitive parameter with its index and interval, and whether its interval is
    clear of the runner-up's (else the two are not separated)."""
    s, c = v.get("sensitivity", {}), v.get("sensitivity_conf", {})
    if not s:
        return "-"
    first, second, gap, widths = _top_two(s, c)
    if s[first] == 0.0:
        return "none (log10 err2 does not vary over the draws)"
    text = f"{first} {fmt(s[first], 2)} +- {fmt(c.get(first, math.nan), 2)}"
    if "first_order" in v:
        f1, f1c = v["first_order"], v.get("first_order_conf", {})
        text += f" (first order {fmt(f1[first], 2)} +- {fmt(f1c.get(first, math.nan), 2)})"
    if second is not None and first in c and gap <= widths:
        text += f" (not separated from {second} {fmt(s[second], 2)} +- {fmt(c.get(second, math.nan), 2)})"
    return text


def quantile(a: np.ndarray, q: float) -> float:
    """Quantile without interpolation (a failed draw is +inf and stays so)."""
    return float(np.quantile(a, q, method="inverted_cdf")) if len(a) else math.nan


def _inf(v: Any) -> str:
    """A quantile for the table: 'failed' for +inf (half the draws or more failed)."""
    return "failed" if isinstance(v, float) and math.isinf(v) else fmt(v)


def lines(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any]) -> list[str]:
    """The answer in Markdown: the design in prose, the table per case, the paper's claim."""
    mc, oat = sweeps(spec)
    names = [a.field for a in mc.axes] if mc else []
    lo, hi = mc.axes[0].bounds if mc else (math.nan, math.nan)
    n_draws = len({r["point"] for r in rows if mc and r["sweep"] == mc.name})
    out = [
        f"The true plant's {', '.join(names)} each times a factor in [{fmt(lo)}, {fmt(hi)}] while the "
        "controller keeps its belief of the nominal plant (the paper's gains, frozen). One at a "
        f"time: {', '.join(fmt(x) for x in (oat.axes[0].values if oat else ()))}; jointly: "
        f"{mc.design if mc else '-'} design, {n_draws} "
        "draws (SALib). A draw fails when half of its seeds fail; its err2 and err2 ratio count as "
        "infinite (a quantile reads 'failed' when that many draws failed); 'not usable' counts the draws "
        "that fail or are beyond the usable-run rule (see Failures). The ratio is err2 over the "
        "nominal plant's err2 for the same controller, formed only where that nominal err2 is above the "
        f"rig's measurement floor ({fmt(ERR2_FLOOR)}); the sensitivity index is of log10 err2 (a "
        "failed draw at the failure level). A controller that fails at the nominal plant (C2; C1 "
        "with the rig's sensors) or tracks below the floor there has no ratio.",
        "",
    ]
    if mc is not None and mc.design == "sobol":
        out[-2] += (" The joint draws are SALib's Saltelli sample of the stated uniform distribution "
                    f"(N = {mc.draws} base samples); the quantiles are over these draws, and the index is "
                    "Sobol's total S_T with its 95 % interval (first order beside it).")
    if mc is not None and mc.design == "morris":
        out[-2] += (" The quantiles are over the points of the Morris trajectories (a grid of levels), "
                    "not over draws of a distribution; the index is Morris' mu* (mean absolute "
                    "elementary effect), not a Sobol index.")
    index = {"morris": "mu*", "sobol": "S_T"}.get(mc.design if mc else "", "-")
    for key, case in numbers["cases"].items():
        out += [
            f"**{key}**",
            "",
            "| controller | err2 nominal | failure rate | not usable | median err2 | 90th pct err2 | "
            f"median ratio | 90th pct ratio | most sensitive to ({index} +- 95 % half-width) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for ctrl, v in case.items():
            top = _top(v)
            out.append(
                f"| {ctrl.upper()} | {fmt(v['err2_nominal'])}{_u_mark(v)} | "
                f"{fmt(v.get('failure_rate'), 2)} | {fmt(v.get('not_usable_rate'), 2)} | "
                f"{_inf(v.get('median_err2'))} | {_inf(v.get('p90_err2'))} | "
                f"{_inf(v.get('median_ratio'))} | {_inf(v.get('p90_ratio'))} | {top} |"
            )
        out.append("")
        out += _paper_claim(case, key)
        out += _sample_size_lines(case, key, mc)
        out += _scenario_lines(case, key, spec)
    return out + _model_lines(rows, numbers)


def _sample_size_lines(case: dict[str, Any], key: str, mc: Any) -> list[str]:
    """Is N large enough? The widest S_T half-width at N/4, N/2, N, and the N the ranking needs."""
    rows = [(c, v["sample_size"]) for c, v in case.items() if "sample_size" in v]
    if not rows:
        return []
    n_base = rows[0][1]["n_base"]
    out = [f"Sample size ({key}): the S_T half-widths on the first N/4, N/2 and all N = {n_base} base "
           "samples,"
           " and the base sample at which the most sensitive parameter would be separated "
           "from the runner-up (half-widths shrinking as 1/sqrt(N)).", "",
           "| controller | widest half-width at " + " / ".join(f"N = {s['n']}" for s in rows[0][1]["steps"])
           + " | top two at N | separated at N | N to separate |",
           "| --- | --- | --- | --- | --- |"]
    for c, ss in rows:
        last = ss["steps"][-1]
        widths = " / ".join(fmt(s["max_conf"], 2) for s in ss["steps"])
        need = ("-" if ss["separated"] else
                (f"~{ss['n_separate']} ({ss['n_separate'] * (len(mc.axes) + 2)} draws)"
                 if ss["n_separate"] else "equal indices"))
        out.append(f"| {c.upper()} | {widths} | {last['top']}, {last['second']} | "
                   f"{'yes' if ss['separated'] else 'no'} | {need} |")
    return [*out, ""]


def _scenario_lines(case: dict[str, Any], key: str, spec: StudySpec) -> list[str]:
    """Each scenario sweep (the 1:50 reading of J22): err2 and its ratio to the nominal."""
    out: list[str] = []
    for sc in scenarios(spec):
        pts = _points(spec, sc)
        head = " | ".join(", ".join(f"{k} = {fmt(v) if isinstance(v, float) else v}" for k, v in p.items())
                          for p in pts)
        out += [f"Scenario `{sc.name}` ({key}): err2 (ratio to the nominal plant's; u = unusable, "
                "x = failed).", "",
                f"| controller | err2 nominal | {head} |",
                "| --- | --- | " + " | ".join("---" for _ in pts) + " |"]
        for c, v in case.items():
            cells = [("x" if p["failed"] else f"{fmt(p['err2'])}{'' if p['usable'] else ' u'} "
                      f"({fmt(p['ratio'], 3)})") for p in v.get("scenarios", {}).get(sc.name, [])]
            out.append(f"| {c.upper()} | {fmt(v['err2_nominal'])}{_u_mark(v)} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _u_mark(v: dict[str, Any]) -> str:
    """`` u`` after the nominal err2 when that run is unusable."""
    return "" if v["nominal_usable"] or v["nominal_failed"] else " u"


def _rate_interval(v: dict[str, Any]) -> tuple[float, float]:
    """The 95 % Wilson interval of a controller's not-usable rate over its draws (each draw one
    Bernoulli trial; a Saltelli sample is quasi-random, so the interval is approximate)."""
    from scipy.stats import binomtest

    n, rate = v.get("draws", 0), v.get("not_usable_rate", math.nan)
    if not n or not math.isfinite(rate):
        return math.nan, math.nan
    ci = binomtest(int(round(rate * n)), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _verdict(case: dict[str, Any], c: str, ref: str) -> str:
    """'Controllers 1, 3 and 4 suffer a much higher sensitivity than SLI' (and SPB): ``more``
    when the controller's not-usable rate (failed or beyond the usable-run rule) is above the
    reference's at both 95 % intervals' unfavourable ends (its low end above the reference's
    high end), ``not more`` when it is below them the other way round, else ``too close to
    call``; with equal rates of 0 or 1 the 90th-percentile err2 ratio decides."""
    (lo_c, hi_c), (lo_r, hi_r) = _rate_interval(case.get(c, {})), _rate_interval(case.get(ref, {}))
    (fa, ra), (fb, rb) = _score(case, c), _score(case, ref)
    if fa == fb and fa in (0.0, 1.0):
        return "more" if ra > rb else "not more"
    if lo_c > hi_r:
        return "more"
    if hi_c < lo_r:
        return "not more"
    return "too close to call"


_PHRASE = {"more": "more sensitive", "not more": "not more sensitive",
           "too close to call": "too close to call"}


def _score(case: dict[str, Any], c: str) -> tuple[float, float]:
    v = case.get(c, {})
    return (v.get("not_usable_rate", math.nan), v.get("p90_ratio", math.nan))


def _paper_claim(case: dict[str, Any], key: str) -> list[str]:
    """The claim of :func:`_verdict` for C1, C3, C4 against SLI and SPB, with the numbers."""
    mine = [c for c in ("c1", "c3", "c4") if c in case]
    out = []

    def rate(c: str) -> str:
        lo, hi = _rate_interval(case.get(c, {}))
        return f"{fmt(_score(case, c)[0], 2)} [{fmt(lo, 2)}, {fmt(hi, 2)}]"

    for ref in (c for c in ("sli", "spb") if c in case):
        parts = [
            f"{c.upper()} {_PHRASE[_verdict(case, c, ref)]} (not-usable rate {rate(c)} vs {rate(ref)}, "
            f"90th pct ratio {fmt(_score(case, c)[1])} vs {fmt(_score(case, ref)[1])})"
            for c in mine
        ]
        out.append(f"- {key}, against {ref.upper()}: " + "; ".join(parts) + ".")
    return [*out, ""] if mine else []


def _model_lines(rows: Sequence[Row], numbers: dict[str, Any]) -> list[str]:
    models = rig_models(rows)

    def read(case: dict[str, Any]) -> dict[str, str]:
        return {f"{c.upper()} more sensitive than {ref.upper()}": _verdict(case, c, ref)
                for ref in ("sli", "spb") if ref in case for c in ("c1", "c3", "c4") if c in case}

    return dependence_lines(per_model(numbers["cases"], models, read), models)
