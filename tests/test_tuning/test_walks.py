"""A parameter's trip goes down the floors: the walks of issue 28, measured on tiny runs."""

from __future__ import annotations

from pathlib import Path

from _walks import counts, walk

from capri_gym.cli import main
from tuning.config import TuneConfig
from tuning.launch import TuneOptions

TINY = ["tune", "--controller", "pd", "--T", "1", "--seeds", "1", "--batch-size", "2", "--no-plots",
        "--no-progress", "--no-stage1", "--restarts", "1"]


def test_a_training_set_runs_config_never_goes_back_up(tmp_path: Path) -> None:
    """``tune --train 1 2``: the TuneConfig reaches launch, then tune_set, then tune's helpers,
    and no function hands it back to a file further up its call stack."""
    args = [*TINY, "--train", "1", "2", "--test", "3", "--trials", "2", "--out", str(tmp_path)]
    walked = counts(walk(lambda: main(args), TuneConfig))
    assert walked["functions"] >= 8  # the walk saw the run
    assert {"tuning/launch.py", "tuning/tune_set.py", "tuning/tune.py"} <= {f for f, _ in walked["order"]}
    assert walked["up_calls"] == []


def test_resume_options_stay_in_launch(tmp_path: Path) -> None:
    """``tune --resume RUN``: the command's options are read in launch.py and go no further."""
    assert main([*TINY, "--traj", "1", "--trials", "2", "--transfer", "1", "--out", str(tmp_path)]) == 0
    (config,) = tmp_path.glob("pd/*/*/config.json")
    walked = counts(walk(lambda: main(["tune", "--resume", str(config.parent), "--trials", "3",
                                       "--no-progress"]), TuneOptions))
    assert {f for f, _ in walked["order"]} == {"tuning/launch.py"}
    assert walked["up_calls"] == []


def test_counts_sees_a_call_back_up_the_stack() -> None:
    calls = [("a.py", "f", ()), ("b.py", "g", ("a.py",)), ("a.py", "h", ("b.py", "a.py")),
             ("b.py", "k", ("a.py",))]
    walked = counts(calls)
    assert walked["up_calls"] == [("b.py", "a.py", "h")]
    assert (walked["functions"], walked["files"], walked["returns"]) == (4, 2, 2)
