"""A damaged study file is a one-line error, never a traceback nor a silent restart (issue 13, item 9)."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest

from capri_gym.cli import main
from tuning.storage import check_study_file, parse_storage

TINY = ["tune", "--controller", "pd", "--traj", "1", "--T", "2", "--seeds", "1", "--batch-size", "2",
        "--no-plots", "--no-progress", "--no-stage1", "--transfer", "1", "--trials", "2", "--restarts", "1"]


def _snapshot(run: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(run.iterdir()) if p.is_file()}


@pytest.fixture(params=["traj1", "train-1+2"])
def run(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[list[str], Path]:
    """A finished run on one trajectory (tuning.tune) or on a training set (tuning.tune_set)."""
    args = [*TINY, "--out", str(tmp_path)]
    if request.param == "train-1+2":
        i = args.index("--traj")
        args[i:i + 2] = ["--train", "1", "2"]
    assert main(args) == 0
    gc.collect()  # close the run's SQLite connections before the study file is tampered with
    (run_dir,) = (tmp_path / "pd" / request.param).iterdir()
    return args, run_dir


def test_a_garbage_study_db_is_named_and_nothing_is_written(run, capsys):
    args, run_dir = run
    (run_dir / "study.db").write_bytes(b"\x00garbage" * 64)
    for name in ("study.db-wal", "study.db-shm"):
        (run_dir / name).unlink(missing_ok=True)
    before = _snapshot(run_dir)
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"study file '{run_dir / 'study.db'}' is not a SQLite database" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert _snapshot(run_dir) == before


def test_an_emptied_study_db_does_not_silently_restart(run, capsys):
    args, run_dir = run
    (run_dir / "study.db").write_bytes(b"")
    for name in ("study.db-wal", "study.db-shm"):
        (run_dir / name).unlink(missing_ok=True)
    keep = {k: v for k, v in _snapshot(run_dir).items() if k in ("best.json", "trials.csv", "command.txt")}
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "holds no trials but" in err and "reports 2" in err and "refusing to overwrite" in err
    assert {k: v for k, v in _snapshot(run_dir).items() if k in keep} == keep


def test_a_journal_that_is_not_one_is_refused(tmp_path):
    path = tmp_path / "journal.log"
    path.write_bytes(b"SQLite format 3\x00....")
    with pytest.raises(ValueError, match="is not an Optuna journal"):
        check_study_file(parse_storage(f"journal:///{path}"))
    check_study_file(parse_storage(f"journal:///{tmp_path / 'new.log'}"))  # a new file is fine
