"""The usable-run rule: its limits come from the paper's tables and from the reproduced runs the
paper accepted (checked here against the committed reproduction), and it judges what it says."""

from __future__ import annotations

import csv
import math

import pytest
from _paths import ROOT

from capri_gym.reproduce.config import load_repro_config
from capri_gym.reproduce.usable import CHATTERING_MAX, SAT_FRAC_MAX, UsableRule, paper_worst_err2


def _ceil2(x: float) -> float:
    """Round up to two significant digits."""
    scale = 10 ** (math.floor(math.log10(x)) - 1)
    return math.ceil(round(x / scale, 9)) * scale


def _accepted_runs() -> list[dict]:
    """The reproduced runs (rig sensors, zero initial state) of the (controller, trajectory,
    gains column) cells that Tables 1-2 print a number for, that the simulation does not fail."""
    paper = load_repro_config().paper
    out = []
    for r in csv.DictReader((ROOT / "results/paper/runs.csv").open()):
        if r["case"] != "paper" or r["x0"] != "zero" or r["failed"] == "True":
            continue
        entry = paper[r["controller"]]["err2"][r["trajectory"]]
        printed = entry if not isinstance(entry, list) else entry[0 if r["gains"] == r["trajectory"] else 1]
        if isinstance(printed, (int, float)):
            out.append(r)
    return out


def test_the_err2_limits_are_the_worst_the_tables_print():
    assert paper_worst_err2() == {1: 84.5, 2: 1300.0, 3: 93.0}


@pytest.mark.parametrize("joint", [1, 2])
def test_the_input_limits_are_the_worst_accepted_reproduced_runs_rounded_up(joint):
    runs = _accepted_runs()
    assert len(runs) >= 15  # PD, SLI, SPB, C1, C3, C4 over the printed columns
    worst_sat = max(float(r[f"sat_frac{joint}_mean"]) for r in runs)
    worst_chat = max(float(r[f"chattering{joint}_mean"]) for r in runs)
    assert SAT_FRAC_MAX[joint] == pytest.approx(_ceil2(worst_sat))
    assert CHATTERING_MAX[joint] == pytest.approx(_ceil2(worst_chat))


def test_every_accepted_reproduced_run_is_usable_on_input():
    """No accepted run is unusable for its input (tracking is another matter: the rig model's PD
    tracks worse on trajectory 1 than anything the paper printed)."""
    rule = UsableRule.paper()
    for r in _accepted_runs():
        metrics = {k: float(v) for k, v in r.items() if k.endswith("_mean") and v}
        reasons = [x for x in rule.reasons(metrics, r["trajectory"], "_mean") if not x.startswith("err2")]
        assert reasons == [], r["run"]


def test_the_rule_names_each_limit_it_finds_crossed():
    rule = UsableRule.paper()
    good = {"failed": False, "err2": 80.0, "sat_frac1": 0.0, "sat_frac2": 0.1, "chattering1": 0.1,
            "chattering2": 0.5}
    assert rule.usable(good, 1) and rule.reasons(good, 1) == []
    assert rule.reasons({**good, "err2": 90.0}, 1) == ["err2 90 > 84.5"]
    assert rule.usable({**good, "err2": 90.0}, 3)  # trajectory 3 accepts up to 93
    assert rule.reasons({**good, "sat_frac2": 0.73, "chattering2": 2.0}, 2) == \
        ["sat_frac2 0.73 > 0.21", "chattering2 2 > 1.1"]
    assert rule.err2_max("user.yaml") == 1300.0  # a user trajectory: the largest of the three
    assert not rule.usable({**good, "failed": True}, 1) and rule.reasons({**good, "failed": True}, 1) == []
    assert rule.usable({**good, "chattering2": None, "sat_frac1": math.nan}, 1)  # not recorded
    assert UsableRule.paper(err2_factor=2.0).usable({**good, "err2": 150.0}, 1)
    with pytest.raises(ValueError, match="err2_factor"):
        UsableRule.paper(err2_factor=0)
