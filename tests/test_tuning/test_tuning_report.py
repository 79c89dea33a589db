"""How tuning results are shown: failed runs counted, units and gain labels said (issue 13)."""

from __future__ import annotations

import numpy as np

from capri_gym.cli import main
from capri_gym.controllers import get_controller
from tuning import report
from tuning.summary import criteria_changes, print_run_summary, worse_tracking


def _cell(objective, err2, n_failed=0, n_diverged=0, n_seeds=4):
    return {"objective": objective, "err1": 1.0, "err2": err2, "chattering2": 0.01, "sat_frac2": 0.0,
            "n_diverged": n_diverged, "n_failed": n_failed, "n_seeds": n_seeds, "gains": {}}


def test_a_failed_cell_shows_the_count_not_its_errors():
    """Item 1: 3 of 4 seeds failed -> '3/4 failed', no bare err2 that reads as a result."""
    matrix = {"traj2": {"paper": _cell(7.5e5, 4.8e4, n_failed=3), "paper:1": _cell(2e6, 0.0, 4, 4)},
              "traj1": {"paper": _cell(40.0, 35.0)}}
    rows = report.transfer_table(matrix)
    assert rows[0] == report.TRANSFER_HEAD and "err2 (1e-4 rad^2 s)" in rows[0]
    assert rows[1] == ["traj2", "paper", "7.5e+05", "failed", "failed", "failed", "3/4 failed (err2 > 1e4)"]
    assert rows[2][-1] == "4/4 failed (4 diverged)"
    assert rows[3][3:] == ["1", "35", "0.01", "0/4"]
    assert all("4.8e+04" not in c for r in rows for c in r)


def test_the_legend_says_which_gains_each_row_is():
    """Item 15: paper vs paper:1 explained."""
    legend = report.transfer_legend({"traj2": {"tuned": {}, "paper:1": {}, "paper": {}}})
    assert legend[0].startswith("tuned: the best gains of this run")
    assert legend[1] == "paper:1: the paper's trajectory-1 gains, frozen on every trajectory"
    assert legend[2].startswith("paper: the paper's gains for that trajectory")


def test_time_series_labels_name_the_gains_and_the_current_is_the_applied_one():
    """Item 4: 'paper:2' on trajectory 2, not a bare 'paper'; Ic2 clipped to the limit."""
    ctrl = get_controller("sli")
    tuned = ctrl.spec.paper_values(1) * 1.1
    sets = report.time_series_sets(ctrl, [1, 2, "user.yaml"], tuned, "paper:1", ctrl.spec.paper_values(1))
    assert list(sets[1]) == ["tuned", "paper:1"]
    assert list(sets[2]) == ["tuned", "paper:1", "paper:2"]
    assert list(sets["user.yaml"]) == ["tuned", "paper:1"]
    np.testing.assert_array_equal(sets[2]["paper:2"], ctrl.spec.paper_values(2))
    cmd = np.array([[[0.5, 200.0], [-3.0, -150.0]]])
    assert report.applied_current(cmd, (2.4, 2.4)).tolist() == [[[0.5, 2.4], [-2.4, -2.4]]]


def _best(tuned, paper, improvement):
    keys = ("err1", "err2", "ic_rms1", "ic_rms2", "chattering1", "chattering2", "sat_frac2")
    return {"controller": "sli", "trajectory": 1, "n_complete": 4, "gains": {"lam1": 1.0},
            "objective": 1.0, "paper_objective": 2.0, "paper_label": "paper:1", "seeds": [0],
            "improvement": improvement, "criteria": dict(zip(keys, tuned)),
            "paper_criteria": dict(zip(keys, paper))}


def test_a_lower_objective_with_worse_tracking_is_visible():
    """Item 6: each criterion's change is shown and worse tracking is named."""
    b = _best([1.0, 50.0, 1, 1, 0.01, 0.01, 0], [1.0, 40.0, 1, 1, 0.1, 0.1, 0], 0.689)
    rows = criteria_changes(b)
    assert rows[2] == ["err2", "1e-4 rad^2 s", "50", "40", "+25.0 %"]
    assert rows[6][-1] == "-90.0 %"
    assert worse_tracking(b) == ["err2"]
    from tuning.tune import RunResult

    lines: list[str] = []
    print_run_summary(RunResult(run_dir=__import__("pathlib").Path("r"), best=b), lines.append)
    text = "\n".join(lines)
    assert "+25.0 %" in text and "note: err2 got worse with the tuned gains" in text
    assert "files in r: summary.md" in text  # item 15: what was written, where


def test_transfer_of_the_paper_gains_counts_the_failed_seeds(capsys):
    """Item 1 end to end: SLI's paper gains on trajectory 2 fail on 3 of the 4 seeds."""
    assert main(["transfer", "--controller", "sli", "--gains", "paper", "--traj", "2"]) == 0
    out = capsys.readouterr().out
    (row,) = [line for line in out.splitlines() if line.startswith("traj2")]
    assert row.split()[3:] == ["failed", "failed", "failed", "3/4", "failed", "(err2", ">", "1e4)"]
    assert "paper: the paper's gains for that trajectory" in out


def test_a_tuned_gain_at_its_bound_is_named_with_the_bound_to_widen():
    """Item 5: lam2 = 0.752 against the lower bound 0.7 of C4 gets a warning and a --bound."""
    from capri_gym.controllers import gain_spec
    from tuning.space import SearchSpace
    from tuning.tune import bound_warnings

    space = SearchSpace.from_spec(gain_spec("c4"))
    gains = gain_spec("c4").paper_values(1).copy()
    gains[space.names.index("lam2")] = 0.752
    found = space.at_bounds(gains)
    assert [(b["gain"], b["side"], b["bound"]) for b in found] == [("lam2", "lower", 0.7)]
    (line,) = bound_warnings({"at_bounds": found})
    assert "tuned lam2 = 0.752 is at its lower search bound 0.7" in line and "--bound lam2=0.07:800" in line
    assert space.at_bounds(gain_spec("c4").paper_values(1)) == []


def test_stage1_is_one_plain_line():
    """Item 14: no 'status optimal' nor 'objective nan (lower bound nan), unsupported'."""
    from tuning.config import TuneConfig
    from tuning.space import SearchSpace
    from tuning.tune import make_setting, stage1_gains, stage1_line

    lines = {}
    for name in ("sli", "c3"):
        ctrl = make_setting(name, 1, TuneConfig()).controller
        _, info = stage1_gains(ctrl, TuneConfig(), SearchSpace.from_spec(ctrl.spec))
        lines[name] = stage1_line(name, info, "paper:1")
    assert lines["sli"].startswith("stage 1: pole placement for SLI, placed poles up to ")
    assert "% off their targets" in lines["sli"]
    assert lines["c3"].startswith("stage 1: no pole-placement stage for C3")
    assert "starts from the paper's gains (paper:1)" in lines["c3"]
    for line in lines.values():
        assert "\n" not in line and "nan" not in line and "optimal" not in line


def test_tuning_on_a_user_trajectory_puts_it_in_the_transfer_matrix(tmp_path, capsys):
    """Item 6: the matrix includes the tuning trajectory itself, beside --transfer's."""
    import json

    from capri_gym.config import config_dir

    user = config_dir() / "trajectory_example.yaml"
    assert main(["tune", "--controller", "pd", "--traj", str(user), "--T", "2", "--seeds", "1", "--trials",
                 "2", "--batch-size", "2", "--no-plots", "--no-progress", "--no-stage1", "--transfer", "1",
                 "--out", str(tmp_path)]) == 0
    (run,) = (tmp_path / "pd" / "traj-trajectory_example").iterdir()
    matrix = json.loads((run / "transfer.json").read_text())["matrix"]
    assert list(matrix) == ["traj-trajectory_example", "traj1"]
    assert "err2 (1e-4 rad^2 s)" in capsys.readouterr().out
