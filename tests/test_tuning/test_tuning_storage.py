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


@pytest.mark.parametrize("directions", [["minimize"], ["minimize", "maximize"]])
def test_a_batch_added_in_one_transaction_reads_back_as_optunas_add_trials(tmp_path, directions):
    """The engine's SQL writer (tuning.storage.add_trials) stores what Optuna's add_trials stores:
    numbers after the study's earlier trials, params with their distributions, values (inf too),
    user and system attributes, intermediate values, states and times; failed trials too."""
    import datetime as dt

    import optuna

    from tuning.storage import add_trials, open_storage, parse_storage

    dists = {"kp": optuna.distributions.FloatDistribution(0.0, 10.0, log=False),
             "lam": optuna.distributions.FloatDistribution(1.0, 100.0, log=True),
             "reg": optuna.distributions.CategoricalDistribution([0, 1, 2])}
    t0 = dt.datetime(2026, 12, 25, 12, 0, 0)

    def batch(k0: int) -> list:
        out = []
        for k in range(k0, k0 + 5):
            values = [float(k), float("inf") if k == k0 + 2 else -k] if len(directions) > 1 else None
            out.append(optuna.trial.create_trial(
                params={"kp": 0.3 * k, "lam": 1.0 + k, "reg": k % 3}, distributions=dists,
                value=None if values else (float("inf") if k == k0 + 2 else 0.25 * k), values=values,
                user_attrs={"criteria": {"err2": k * 1.5, "lane_costs": [1.0, None]}, "origin": "cma:0"},
                system_attrs={"fixed_params": {"kp": 1.0}}, intermediate_values={0: 1.0, 3: float(k)}))
            out[-1].datetime_start, out[-1].datetime_complete = t0, t0 + dt.timedelta(seconds=k)
        out.append(optuna.trial.create_trial(params={"kp": 1.0, "lam": 2.0, "reg": 0}, distributions=dists,
                                             state=optuna.trial.TrialState.FAIL))
        return out

    studies = []
    for name, add in (("optuna", lambda s, ts: s.add_trials(ts)), ("engine", add_trials)):
        storage = open_storage(parse_storage(f"sqlite:///{tmp_path}/{name}.db"))
        study = optuna.create_study(storage=storage, study_name="s", directions=directions)
        study.add_trials(batch(0)[:1])  # an earlier trial: numbers continue after it
        add(study, batch(10))
        add(study, batch(20))
        studies.append(optuna.load_study(study_name="s", storage=open_storage(
            parse_storage(f"sqlite:///{tmp_path}/{name}.db"))))

    def seen(study):
        return [(t.number, t.state, t.values, t.params, t.distributions, t.user_attrs, t.system_attrs,
                 t.intermediate_values, t.datetime_start if t.state.name == "COMPLETE" else None,
                 t.datetime_complete if t.state.name == "COMPLETE" else None)
                for t in study.get_trials(deepcopy=False)]

    want, got = seen(studies[0]), seen(studies[1])
    assert len(got) == 13 and [g[0] for g in got] == list(range(13))
    assert got == want
