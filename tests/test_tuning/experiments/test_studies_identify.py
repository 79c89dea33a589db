"""``capri study identify``: strict study file, the quick variant end to end (resume, files,
fitted profile), and recovery of known knob values from a synthetic target."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml
from _paths import ROOT

from capri_gym.artefacts import get_profile
from capri_gym.config import load_config
from capri_gym.scenario import Scenario
from tuning.experiments.identify.fit import identify
from tuning.experiments.identify.study import parse_identify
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
            "sim": {"T": 3.0},
            "fit": {"trajectory": 1, "trials": 24, "sampler": "tpe", "seed": 0},
            "validate": [2],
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
    v = {x["knob"]: x for x in res["verdicts"]}
    lo, hi = v["k_true"]["interval"]
    assert v["k_true"]["verdict"] == "identified", v["k_true"]
    assert lo <= 1.15 <= hi, v["k_true"]
    assert hi - lo < 0.3  # narrower than half the range: the tables pin it down
    assert v["no_effect"]["verdict"] == "not identifiable", v["no_effect"]
    slice_ = res["slices"]["no_effect"]["loss"]
    assert max(slice_) == min(slice_)  # exactly no effect
    # the fit cells of the fitted model beat the default point's
    assert res["validation"]["rows"]["fitted"]["fit"] < res["validation"]["rows"]["default"]["fit"]


def test_quick_variant_end_to_end_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "identify-quick"
    paper_before = get_profile("paper")
    res = run_named_study(
        "identify", quick=True, out=out, progress=False, command=["capri", "study", "identify"]
    )
    for name in (
        "README.md",
        "results.json",
        "cells.csv",
        "trials.csv",
        "slices.csv",
        "registers.csv",
        "fitted_profile.yaml",
        "fitted.json",
        "provenance.json",
        "study.db",
        "figures/loss_slices.png",
        "figures/predicted_vs_paper.png",
    ):
        assert (out / name).is_file(), name
    text = (out / "README.md").read_text()
    first = text.split("\n\n")[1]
    assert "trivial predictor" in first and "beat" in first and "Knobs" in first and "reject" in first
    r = json.loads((out / "results.json").read_text())
    rows = r["validation"]["rows"]
    assert set(rows) == {"ideal", "default", "fitted", "trivial"}
    assert rows["trivial"]["fit"] == 0.0  # the trivial predictor is the paper on the fit cells
    assert len(r["trials"]) == 10 and len(r["folds"]) == 2
    n_combos = len(r["registers"]["combos"])
    assert n_combos == 3 * 2 * 2  # M5 x M9 x M14; M11 (trajectory 3 only) does not touch these cells
    assert r["registers"]["heldout_registers"] == ["M11_traj3_filter"]
    # the fitted profile loads, and is not a default
    prof = get_profile(out / "fitted_profile.yaml")
    assert prof.friction is not None and get_profile("paper") == paper_before
    fitted = json.loads((out / "fitted.json").read_text())
    Scenario.from_overrides(fitted["scenario"])
    # a rerun resumes: no new trial, no new evaluation
    again = run_named_study("identify", quick=True, out=out, progress=False)
    assert again.stats.computed == 0
    assert len(again.result["trials"]) == 10
    assert again.result["best"] == res.result["best"]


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
