"""The transfer answer in err2 with intervals: its verdict rule, its report from held_out.json,
and (slow tier) a tiny end-to-end run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _paths import ROOT

from tuning.experiments.transfer_answer import held_out


def _values(tuned: float, paper: float, R: int = 3, S: int = 4) -> dict:
    rng = np.random.default_rng(0)
    x = np.vstack([tuned * (1 + 0.01 * rng.standard_normal((R, S))), paper * np.ones((1, S))])
    return {"err2": x, "objective": x}


def test_the_verdict_holds_only_where_every_upper_end_is_at_most_one():
    good = held_out.verdicts({"1": _values(0.5, 1.0), "2": _values(0.8, 1.0), "3": _values(0.9, 1.0)},
                             [3.0, 1.0, 2.0])
    assert good["err2"]["no_worse_on_all"] and good["err2"]["worst_high"] < 1.0
    bad = held_out.verdicts({"1": _values(0.5, 1.0), "2": _values(0.99, 1.0), "3": _values(3.0, 1.0)},
                            [3.0, 1.0, 2.0])
    assert not bad["err2"]["no_worse_on_all"] and bad["err2"]["worst_high"] == pytest.approx(3.0, rel=0.05)
    for p in bad["err2"]["trajectories"].values():
        assert p["low"] <= p["high"]
    failed = _values(1.0, 1.0)
    failed["err2"][:-1] = np.nan  # every restart fails on every seed
    v = held_out.verdicts({"1": failed}, [1.0, 2.0, 3.0])["err2"]
    assert math.isinf(v["trajectories"]["1"]["high"]) and not v["no_worse_on_all"]


def test_the_committed_report_rewrites_from_its_json(tmp_path):
    data = json.loads((ROOT / "results/tuning/transfer/held_out.json").read_text())
    held_out.report(data, tmp_path)
    committed = (ROOT / "results/tuning/transfer/held_out.md").read_text()
    assert (tmp_path / "held_out.md").read_text() == committed
    assert set(data["controllers"]) == {"sli", "spb", "c3", "c4"}
    for sets in data["controllers"].values():
        assert not any(t in ("2", "3") for s in sets.values() for t in s["train"])  # never trained on 2-3


@pytest.mark.slow
def test_a_tiny_run_end_to_end(tmp_path):
    argv = ["--controllers", "sli", "--trials", "4", "--T", "2", "--eval-seeds", "2", "--work",
            str(tmp_path / "runs"), "--out", str(tmp_path)]
    assert held_out.main(argv) == 0
    data = json.loads((tmp_path / "held_out.json").read_text())
    assert set(data["controllers"]["sli"]) == set(held_out.SETS)
    one = data["controllers"]["sli"]["1"]
    assert one["restarts"] == len(one["gains"]) == len(one["search"]) == 4
    assert np.array(one["values"]["3"]["err2"]).shape == (5, 2)  # 4 restarts and the paper's gains
    assert (tmp_path / "held_out.png").is_file()


def test_the_committed_verdicts_recompute_from_the_committed_values():
    """Each set's verdicts come back from its stored per-restart, per-seed values (err2 with
    JSON's null for a failed seed) and its search values."""
    data = json.loads((ROOT / "results/tuning/transfer/held_out.json").read_text())
    for sets in data["controllers"].values():
        for s in sets.values():
            values = {t: {k: np.array([[math.nan if v is None else v for v in row] for row in m], dtype=float)
                          for k, m in d.items()} for t, d in s["values"].items()}
            again = held_out._tagged(held_out.verdicts(values, s["search"]))
            assert _untagged(again) == _untagged(s["verdicts"])


def _untagged(x):
    """The committed file predates the inf/nan tags: both forms as JSON's null."""
    if isinstance(x, dict):
        return {k: _untagged(v) for k, v in x.items()}
    return None if x in ("inf", "nan") else x
