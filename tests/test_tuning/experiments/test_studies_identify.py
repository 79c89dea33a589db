"""``capri study identify``: strict study file, the quick variant end to end (resume, files,
fitted profile), and recovery of known knob values from a synthetic target."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from _paths import ROOT

from capri_gym.artefacts import get_profile
from capri_gym.config import load_config
from capri_gym.scenario import Scenario
from tuning.experiments.identify.fit import table_cells, trivial_loco, trivial_loto
from tuning.experiments.identify.pipeline import identify
from tuning.experiments.identify.power import printed_halfwidth, scatter_target
from tuning.experiments.identify.search import ModelSpace
from tuning.experiments.identify.study import Evaluator, paper_target, parse_identify
from tuning.experiments.studies.command import main as study_main
from tuning.experiments.studies.run import run_named_study

STUDY = ROOT / "configs" / "studies" / "identify.yaml"


def _synthetic() -> dict:
    """Two knobs: the true stiffness (C4 and SLI feel it) and a divergence bound that no run
    reaches (no effect at all); the target is the simulator at k_true = 1.15 on other seeds."""
    return {
        "identify": {
            "controllers": ["sli", "c4"],
            "base": {"artefacts": "paper"},
            "rows": {"ideal": {"artefacts": "ideal"}, "default": {"artefacts": "paper"}},
            "seeds": [0, 1],
            "check_seeds": [5, 6],
            "noise_sets": 2,
            "sim": {"T": 3.0},
            "fit": {"trajectories": [1], "trials": 24, "restarts": 1, "sampler": "tpe", "seed": 0,
                    "batch": 8},
            "cv": {"loco": False, "loto": False},
            "slices": {"points": 9},
            "knobs": {
                "k_true": {"field": "true.k", "range": [0.7, 1.3], "default": 1.0},
                "no_effect": {"field": "sim.max_speed", "range": [300.0, 600.0], "default": 500.0},
            },
            "target": {"synthetic": {"k_true": 1.15}, "seeds": [100, 101]},
        }
    }


def test_synthetic_target_recovers_the_identifiable_knob(tmp_path: Path) -> None:
    spec = parse_identify(_synthetic(), "synthetic")
    res = identify(spec, tmp_path, progress=False)
    v = {x["knob"]: x for x in res["fit"]["verdicts"]["knobs"]}
    lo, hi = v["k_true"]["interval"]
    assert v["k_true"]["verdict"] == "identified", v["k_true"]
    assert lo <= 1.15 <= hi, v["k_true"]
    assert hi - lo < 0.3  # narrower than half the range: the tables pin it down
    assert v["no_effect"]["verdict"] == "not identifiable", v["no_effect"]
    slice_ = [s["loss"] for s in res["fit"]["slices"] if s["name"] == "no_effect"]
    assert len(slice_) >= 9 and max(slice_) == min(slice_)  # exactly no effect
    # on the report seeds the fitted model beats the default point on the fitted cells
    assert res["rows"]["fitted"]["loss"] < res["rows"]["default"]["loss"]
    assert len(res["trials"]) == 24 and res["folds"] == []


def test_the_batched_cells_equal_the_cell_by_cell_ones() -> None:
    """A point's cells from one batched call (lanes of several points, gain columns and seeds)
    are the per-cell runs' bit for bit."""
    spec = parse_identify(_synthetic(), "synthetic")
    ev = Evaluator(spec, None)
    points = [({"k_true": 1.0, "no_effect": 500.0}, {}), ({"k_true": 0.8, "no_effect": 400.0}, {})]
    cells = (("sli", "2/2"), ("sli", "2/1"), ("c4", "1/1"))
    batched = ev.batch_views(points, cells, (0, 1))
    for (knobs, regs), view in zip(points, batched):
        one = ev.view(knobs, regs, ["1/1", "2/2", "2/1"], (0, 1))
        assert {k: one[k] for k in cells} == view


def test_the_fit_cells_drop_the_columns_that_repeat_an_experiment() -> None:
    """Columns t/1 whose paper gains equal the controller's own t/t gains are the same run:
    3/1 of PD, SLI, SPB, C2, C3, C4 and 2/1 of SPB and C1; 27 of the 35 cells are left."""
    spec = parse_identify(load_config(STUDY), "identify")
    cells, dropped = table_cells(spec, paper_target())
    assert {(d["controller"], d["column"]) for d in dropped} == {
        ("pd", "3/1"), ("sli", "3/1"), ("spb", "3/1"), ("c2", "3/1"), ("c3", "3/1"), ("c4", "3/1"),
        ("spb", "2/1"), ("c1", "2/1")}
    assert len(cells) == 27 and ("c1", "3/1") in cells  # C1's 3/1 has its own gains (the paper: x)


def test_the_model_space_maps_knobs_and_registers_both_ways() -> None:
    spec = parse_identify(load_config(STUDY), "identify")
    space = ModelSpace(spec.knobs, spec.registers)
    regs = dict(spec.default_registers, M7_saturation=[7.5, 4.75], M3_M4_variant="two_rotors")
    knobs = dict(spec.defaults, delay=0.00075)
    v = space.vector_of(knobs, regs)
    assert space.point(v) == (knobs, regs)
    assert np.allclose(space.from_unit(space.to_unit(v)), v)
    assert space.params(v)["M7_saturation"] == 3  # the register's index, as Optuna's categorical
    u = np.full((1, space.size), 0.999)
    top = space.point(space.from_unit(u)[0])
    assert top[0]["delay"] == 0.001 and top[1]["M3_M4_variant"] == "chain50b"  # the last choice
    with pytest.raises(ValueError, match="M9_a"):
        space.vector_of(knobs, dict(regs, M9_a=3.0))


def test_trivial_predictors_and_printed_precision() -> None:
    target = {("a", "1/1"): {"failed": False, "err1": 1.0, "err2": 10.0},
              ("b", "1/1"): {"failed": False, "err1": 4.0, "err2": 1000.0},
              ("c", "1/1"): {"failed": True, "err1": None, "err2": None},
              ("a", "2/2"): {"failed": False, "err1": 9.0, "err2": 1.0}}
    loco = trivial_loco(target, (("a", "1/1"),), (("b", "1/1"), ("c", "1/1")))
    assert loco[("a", "1/1")] == {"failed": False, "err1": pytest.approx(4.0), "err2": pytest.approx(1000.0)}
    loto = trivial_loto(target, (("a", "2/2"),), (1,))
    assert loto[("a", "2/2")]["err2"] == pytest.approx(10.0)
    assert trivial_loto(target, (("c", "2/2"),), (1,))[("c", "2/2")]["failed"]
    assert printed_halfwidth(9.0) == pytest.approx(0.5 / 9)
    assert printed_halfwidth(0.346) == pytest.approx(0.0005 / 0.346)
    assert printed_halfwidth(1300.0) == pytest.approx(50 / 1300)
    view = {("a", "1/1"): {"failed": False, "err1": 1.0, "err2": 10.0}, ("c", "1/1"): {"failed": True}}
    one = scatter_target(view, target, "residual", 0.3, np.random.default_rng(1))
    assert one == scatter_target(view, target, "residual", 0.3, np.random.default_rng(1))
    assert one[("a", "1/1")]["err2"] != 10.0 and one[("c", "1/1")] == {"failed": True}
    printed = {("a", "1/1"): {"failed": False, "err1": 0.35, "err2": 12.0}}  # +-0.005, +-0.5
    r = scatter_target(view, printed, "rounding", 0.0, np.random.default_rng(1))[("a", "1/1")]
    assert 0 < abs(r["err2"] / 10.0 - 1) <= 0.5 / 12 and 0 < abs(r["err1"] - 1.0) <= 0.005 / 0.35


def test_quick_variant_end_to_end_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "identify-quick"
    paper_before = get_profile("paper")
    run_named_study("identify", quick=True, out=out, progress=False, command=["capri", "study", "identify"])
    for name in (
        "README.md",
        "results.json",
        "cells.csv",
        "trials.csv",
        "slices.csv",
        "folds.csv",
        "power.csv",
        "joint_fit_profile.yaml",
        "joint_fit.json",
        "provenance.json",
        "study.db",
        "figures/loss_slices.png",
        "figures/predicted_vs_paper.png",
        "figures/power.png",
    ):
        assert (out / name).is_file(), name
    assert not (out / "fitted_profile.yaml").exists()  # the earlier method's file is not written
    text = (out / "README.md").read_text()
    first = text.split("\n\n")[1]
    assert "Power test" in first and "trivial predictor" in first and "Knobs" in first
    assert text.rstrip().splitlines()[-1].startswith("**Verdict.**")
    r = json.loads((out / "results.json").read_text())
    assert len(r["trials"]) == 2 * 8  # two restarts of eight trials
    assert [f["fold"] for f in r["folds"]] == ["without sli", "without c4", "without trajectory 1",
                                               "without trajectory 2", "without trajectory 3"]
    assert all(f["trials"] == 4 for f in r["folds"])
    assert [x["truth"] for x in r["power"]["rows"]] == ["default", "paper fit"]
    assert set(r["fit"]["agree"]) == {*(k["knob"] for k in r["fit"]["verdicts"]["knobs"]),
                                      *(g["register"] for g in r["fit"]["verdicts"]["registers"])}
    # the fitted profile loads, and is not a default
    prof = get_profile(out / "joint_fit_profile.yaml")
    assert prof.friction is not None and get_profile("paper") == paper_before
    fitted = json.loads((out / "joint_fit.json").read_text())
    Scenario.from_overrides(fitted["scenario"])
    # a rerun resumes every search: no new trial, the same best
    again = run_named_study("identify", quick=True, out=out, progress=False)
    assert again.result["trials"] == r["trials"]
    assert again.result["fit"]["best"] == r["fit"]["best"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["knobs"]["clip"].update(field="artefacts.nothing.x"), "knob 'clip'"),
        (lambda d: d["knobs"]["clip"].update(range=[14.0, 5.0]), "low < high"),
        (lambda d: d["knobs"]["cutoff"].update(range=[0.0, 200.0]), "log range needs low > 0"),
        (lambda d: d["knobs"]["delay"].update(default=5.0), "outside the range"),
        (
            lambda d: d["registers"]["M12_spb_correction"].update(field="controller.nope"),
            "controller.<option>",
        ),
        (lambda d: d["registers"]["M12_spb_correction"].update(values=["velocity", "sideways"]), "sideways"),
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d.update(target={"synthetic": {"nope": 1.0}}), "unknown knob"),
        (lambda d: d["power"]["truths"]["drawn"].update(knobs={"k_true": 2.0}), "outside its range"),
        (lambda d: d["power"]["truths"]["drawn"].update(registers={"M9_a": 3.0}), "register M9_a"),
        (lambda d: d["power"].update(scatter=["loud"]), "loud"),
        (lambda d: d["fit"].update(trajectories=[1, 4]), "fit.trajectories"),
    ],
)
def test_bad_study_files_are_one_line_errors(tmp_path: Path, edit, message, capsys) -> None:
    data = copy.deepcopy(load_config(STUDY))
    edit(data["identify"])
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=None) as exc:
        parse_identify(data, "bad")
    assert message in str(exc.value) and "\n" not in str(exc.value)
    assert study_main([str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("capri study: error:") and len(err.splitlines()) == 1 and message in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("sampler", ["tpe", "cma"])
def test_a_shorter_budget_reads_the_first_trials_of_a_longer_search(tmp_path: Path, sampler: str) -> None:
    """The joint fit of budget B on a study that holds a longer run (the convergence curves')
    gets the trials a search of budget B runs, in the same order, when the two budgets give TPE
    the same start-up phase (batch 4: 10 random trials for both 40 and 80)."""
    import dataclasses

    from tuning.experiments.identify.fit import objective_for, search

    spec = parse_identify(_synthetic(), "synthetic")
    spec = dataclasses.replace(spec, sampler=sampler, batch_size=4)
    ev = Evaluator(spec, None)
    target = paper_target()
    cells, _ = table_cells(spec, target)
    obj = objective_for(spec, ev, target, cells)

    def order(runs: list) -> list:
        return [[(t["number"], t["vector"], t["loss"]) for t in sorted(r, key=lambda t: t["number"])]
                for r in runs]

    long = search(spec, obj, tmp_path / "long.db", "joint", 2, 80, False)
    short = search(spec, obj, tmp_path / "short.db", "joint", 2, 40, False)
    assert [len(r) for r in long] == [80, 80]
    cut = search(spec, obj, tmp_path / "long.db", "joint", 2, 40, False)  # runs nothing new
    assert order(cut) == order(short)
    assert order(cut) == [r[:40] for r in order(long)]
    assert len({t[2] for r in order(long) for t in r[10:]}) > 1  # past the start-up, still searching


def test_the_committed_convergence_curves_give_their_budget() -> None:
    """The budgets and the favoured sampler of results/studies/identify/convergence recompute
    from its curves (the doubling rule, the lower median at the end)."""
    from tuning.experiments.convergence import budget_rule
    from tuning.experiments.identify.convergence import LABEL, read

    results = read(ROOT / "results" / "studies" / "identify" / "convergence")
    assert {r["sampler"] for r in results} >= {"tpe", "cma"}
    for r in results:
        c = np.asarray(r["curves"])
        assert c.shape == (r["restarts"], r["trials"]) and r["restarts"] >= 5
        assert np.all(np.diff(c, axis=1) <= 0)  # best so far never rises
        assert budget_rule(c) == r["budget"]
    best = min(results, key=lambda r: float(np.median(np.asarray(r["curves"])[:, -1])))
    data = json.loads((ROOT / "results/studies/identify/convergence/convergence.json").read_text())
    assert data["defaults"][LABEL]["sampler"] == best["sampler"]
    assert data["defaults"][LABEL]["budget"] == (best["budget"] or best["trials"])
