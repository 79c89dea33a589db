"""The studies' figures (matplotlib Agg): every plot of a study report, drawn from its table
rows and the numbers of its answer (:mod:`tuning.experiments.studies.answers`); no rule is
decided here."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tuning.experiments.studies.answers import period, sensors, stiffness, uncertainty
from tuning.experiments.studies.answers.common import (
    cases,
    ctrls,
    gain_sets,
    nominal_value,
    ok,
    one,
    profile_label,
    usable,
)
from tuning.experiments.studies.answers.sensors import setting
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row, fmt, select
from tuning.report import pyplot

__all__ = ["plot_metric", "plot_err2", "FIGURES", "GROUPS"]

GROUPS = (("pd", "sli", "spb"), ("sli", "c1", "c2", "c3", "c4"))
"""Panels of the stiffness figures: the rigid-model designs, then the flexible-joint designs
with SLI (the reference of the 2x rule) beside them."""


def stiffness_figures(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any],
                      folder: Path) -> list[Path]:
    """err2 against k per (trajectory, sensors), the flexible mode on a second axis."""
    f = stiffness.flex_hz()
    c = float(f(1.0))
    secondary = (lambda k: f(k), lambda hz: (np.asarray(hz, dtype=float) / c) ** 2, "flexible mode (Hz)")
    gains = stiffness.reported_gains(rows)
    return [
        plot_err2(select(rows, trajectory=traj, artefacts=art), stiffness.AXIS,
                  folder / f"err2_traj{traj}_{profile_label(art)}.png",
                  f"err2 against joint stiffness, trajectory {traj}, {profile_label(art)} sensors",
                  nominal=nominal_value(spec, stiffness.AXIS), secondary=secondary,
                  xlabel="joint stiffness k (N m/rad)",
                  guides=_stiffness_guides(select(rows, trajectory=traj, artefacts=art, gains=gains),
                                           numbers["cases"][f"traj{traj}/{art}"].get(gains, {}), gains),
                  groups=GROUPS)
        for traj, art in cases(rows)
    ]


def _stiffness_guides(rows: Sequence[Row], case: dict[str, Any],
                      gains: str) -> Callable[[Any, Sequence[str]], None]:
    """The 2x band (below SLI's err2 / 2, where a design beats SLI by 2x) and, per design of the
    panel, the largest k below which it does at every grid point (the crossover)."""
    def draw(ax: Any, panel: Sequence[str]) -> None:
        sli = sorted((r for r in rows if r["controller"] == "sli" and ok(r)), key=lambda r: r[stiffness.AXIS])
        if sli:
            k = [r[stiffness.AXIS] for r in sli]
            half = [r["err2_mean"] / 2.0 for r in sli]
            y0, y1 = ax.get_ylim()
            ax.fill_between(k, [y0] * len(k), half, color="0.85", alpha=0.5, lw=0,
                            label=f"2x band: below SLI's err2 / 2 ({gains})")
            ax.set_ylim(y0, y1)
        for j, (d, v) in enumerate(case.get("beats_sli_2x", {}).items()):
            if d in panel and v.get("below_k") is not None:
                ax.axvline(v["below_k"], color="0.3", lw=0.9, ls=(0, (1, 2 + j)),
                           label=f"{d.upper()} beats SLI 2x up to k = {fmt(v['below_k'])}")
    return draw


def period_figures(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any],
                   folder: Path) -> list[Path]:
    """err2 against the control period (ms) per (trajectory, sensors)."""
    field = period.axis(spec)
    return [
        plot_err2(select(rows, trajectory=traj, artefacts=art), field,
                  folder / f"err2_traj{traj}_{profile_label(art)}.png",
                  f"err2 against the control period, trajectory {traj}, {profile_label(art)} sensors",
                  nominal=period.nominal_period(spec) * 1e3, x_of=lambda r: r[field] * 1e3,
                  xlabel="control period Ts (ms)")
        for traj, art in cases(rows)
    ]


def sensors_figures(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any],
                    folder: Path) -> list[Path]:
    """Per (trajectory, sensors): err2 and Ic2 chattering against each swept field, then the
    chattering of every controller at every setting."""
    axes = sensors.axes(spec)
    out = []
    for traj, art in cases(rows):
        rs = select(rows, trajectory=traj, artefacts=art)
        lab = profile_label(art)
        for sname, a in axes:
            sw = [r for r in rs if r["sweep"] == sname]
            if len({r[a.field] for r in sw}) < 2:
                continue
            kw = _axis_style(spec, sw, a)
            out.append(plot_err2(sw, a.field, folder / f"err2_{sname}_traj{traj}_{lab}.png",
                                 f"err2 against {a.label}, trajectory {traj}", **kw))
            out.append(plot_metric(sw, a.field, folder / f"chattering2_{sname}_traj{traj}_{lab}.png",
                                   f"Ic2 chattering against {a.label}, trajectory {traj}",
                                   metric="chattering2_mean", ylabel="chattering Ic2 (A/sample)", **kw))
        out.append(_sensor_bars(rs, axes, folder / f"chattering2_all_traj{traj}_{lab}.png",
                                f"Ic2 chattering per sensor setting, trajectory {traj}, {lab} base"))
    return out


def _axis_style(spec: StudySpec, rows: Sequence[Row], a: Any) -> dict[str, Any]:
    """Log or linear x, categorical ticks for non-numeric settings, the rig's value."""
    vals = sorted({r[a.field] for r in rows}, key=lambda v: (isinstance(v, bool), v))
    num = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    pos = {v: i for i, v in enumerate(vals)}
    kw: dict[str, Any] = {"log_x": num and a.log or (num and min(vals) > 0 and max(vals) / min(vals) > 20)}
    if not num:
        kw.update(x_of=lambda r, f=a.field, p=pos: p[r[f]], log_x=False,
                  ticks=[(i, str(v)) for v, i in pos.items()])
    kw["xlabel"] = a.label
    nom = spec.nominal.get(a.field)
    if nom is not None and num:
        kw["nominal"] = nom
    return kw


def uncertainty_figures(spec: StudySpec, rows: Sequence[Row], numbers: dict[str, Any],
                        folder: Path) -> list[Path]:
    """Per (trajectory, sensors): the one-at-a-time tornado and the sensitivity bars."""
    mc, oat = uncertainty.sweeps(spec)
    out = []
    for traj, art in cases(rows):
        case = numbers["cases"][f"traj{traj}/{art}"]
        lab = profile_label(art)
        if oat is not None:
            out.append(_tornado(case, oat, folder / f"tornado_traj{traj}_{lab}.png",
                                f"err2 / nominal err2, one parameter at a time, trajectory {traj}, {lab}"))
        if mc is not None and any("sensitivity" in v for v in case.values()):
            out.append(_sens_bars(case, mc, folder / f"sensitivity_traj{traj}_{lab}.png",
                                  f"{mc.design} sensitivity of log10 err2, trajectory {traj}, {lab}"))
    return out


FIGURES: dict[str, Callable[[StudySpec, Sequence[Row], dict[str, Any], Path], list[Path]]] = {
    "stiffness": stiffness_figures,
    "period": period_figures,
    "sensors": sensors_figures,
    "uncertainty": uncertainty_figures,
}
"""Report kind -> its figures."""


def _sensor_bars(rows: Sequence[Row], axes: Sequence[tuple[str, Any]], path: Path, title: str) -> Path:
    """Ic2 chattering (log) per controller at every sensor setting (frozen: solid, re-tuned: hatched)."""
    plt = pyplot()
    points = list(dict.fromkeys(r["point"] for r in rows))
    controllers = ctrls(rows)
    sets = gain_sets(rows)
    fig, ax = plt.subplots(figsize=(min(14.0, max(7.0, 0.8 * len(points))), 4.8), constrained_layout=True)
    w = 0.8 / max(1, len(controllers) * len(sets))
    labels = []
    for i, p in enumerate(points):
        r0 = next(r for r in rows if r["point"] == p)
        labels.append(("rig" if r0["nominal"] else setting(r0, axes) or p).replace("tachometer ", "tach "))
        for j, c in enumerate(controllers):
            for k, g in enumerate(sets):
                r = one(rows, point=p, controller=c, gains=g)
                x = i + (j * len(sets) + k) * w
                if r is None or not ok(r):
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

def _tornado(case: dict[str, Any], sweep: Any, path: Path, title: str) -> Path:
    plt = pyplot()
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
    plt = pyplot()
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


def plot_metric(
    rows: Sequence[Row],
    axis: str,
    path: Path,
    title: str,
    metric: str = "err2_mean",
    ylabel: str = "err2 (1e-4 rad^2 s)",
    log_x: bool = True,
    nominal: float | None = None,
    secondary: tuple[Callable, Callable, str] | None = None,
    x_of: Callable | None = None,
    ticks: Sequence[tuple[float, str]] | None = None,
    xlabel: str | None = None,
    guides: Callable[[Any, Sequence[str]], None] | None = None,
    groups: Sequence[Sequence[str]] | None = None,
) -> Path:
    """``metric`` (log) against ``axis``, one colour per controller, frozen gains solid and
    re-tuned dashed, failed points as x above the curves, unusable points (they ran, beyond
    the usable-run rule) circled, the nominal value as a vertical line.

    Parameters
    ----------
    rows
        Rows of one trajectory and profile (:func:`table`).
    axis
        Column of the x values; ``x_of(row)`` replaces it when given.
    secondary
        (forward, inverse, label) of a second x axis on top (e.g. the flexible-mode frequency).
    ticks
        Optional (x, label) tick marks (categorical axes).
    guides
        ``guides(ax, controllers)`` draws a study's own marks on a panel (the 2x band, crossovers).
    groups
        Controllers per panel, side by side on one y scale (default: every controller on one).
    """
    plt = pyplot()
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    panels = [[c for c in g if c in ctrls] for g in groups] if groups else [ctrls]
    panels = [p for p in panels if p]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels) + 1.0, 4.8), squeeze=False,
                             sharey=True, constrained_layout=True)
    ymax = max([r[metric] for r in rows if not r["failed"] and np.isfinite(r[metric])] or [1.0])
    x_of = x_of or (lambda r: r[axis])
    for ax, panel in zip(axes[0], panels):
        _panel(ax, rows, panel, ctrls, metric, ymax, x_of)
        ax.set_yscale("log")
        if log_x:
            from matplotlib.ticker import FuncFormatter

            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        if nominal is not None:
            ax.axvline(nominal, color="k", lw=0.8, ls=":", label="rig (nominal)")
        if guides is not None:
            guides(ax, panel)
        if ticks:
            ax.set_xticks([t for t, _ in ticks], [s for _, s in ticks], rotation=30, ha="right")
        ax.set_xlabel(xlabel or axis)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        if secondary is not None:
            fwd, inv, lab = secondary
            sec = ax.secondary_xaxis("top", functions=(fwd, inv))
            sec.set_xlabel(lab)
            if log_x:
                from matplotlib.ticker import FuncFormatter

                sec.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
                sec.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    axes[0][0].set_ylabel(f"{ylabel}\nx on top: failed (thick: paper gains); circled: unusable")
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panel(ax: Any, rows: Sequence[Row], panel: Sequence[str], ctrls: Sequence[str], metric: str,
           ymax: float, x_of: Callable) -> None:
    """The curves of ``panel``'s controllers (colours by their place among every controller)."""
    for c in panel:
        j = ctrls.index(c)
        for label, ls in (("frozen", "-"), ("retuned", "--")):
            rs = sorted(select(rows, controller=c, gains=label), key=x_of)
            if not rs:
                continue
            x = np.array([x_of(r) for r in rs], dtype=float)
            y = np.array([np.nan if r["failed"] else r[metric] for r in rs], dtype=float)
            ax.plot(x, y, ls, color=f"C{j}", marker="o" if label == "frozen" else None, ms=3,
                    label=f"{c.upper()} {'paper gains' if label == 'frozen' else 're-tuned'}")
            unusable = np.array([ok(r) and not usable(r) for r in rs])
            if unusable.any():
                ax.plot(x[unusable], y[unusable], "o", mfc="none", color=f"C{j}", ms=8, mew=1.2)
            bad = np.array([r["failed"] for r in rs])
            if bad.any():
                lift = ymax * 3.0 * 1.35 ** (2 * j + (label == "retuned"))  # one row per controller
                ax.plot(x[bad], np.full(bad.sum(), lift), "x", color=f"C{j}",
                        ms=7 if label == "frozen" else 5, mew=2 if label == "frozen" else 1)


def plot_err2(rows: Sequence[Row], axis: str, path: Path, title: str, **kw: Any) -> Path:
    """:func:`plot_metric` of err2."""
    return plot_metric(rows, axis, path, title, **kw)
