"""``tune`` end to end on tiny budgets: resume, journal workers, SIGKILL, bad input, best.json.

Runs are 2 s long (metrics over 1-2 s), one or two noise seeds, a few trials of two per batch.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from _paths import ROOT

from capri_gym.cli import main
from capri_gym.controllers import get_controller
from tuning.config import TuneConfig, load_tune_config
from tuning.launch import TuneOptions, merged_config
from tuning.objective import Objective, ObjectiveConfig
from tuning.storage import open_storage, parse_storage
from tuning.tune import make_setting

TINY = ["tune", "--controller", "pd", "--traj", "1", "--T", "2", "--seeds", "1", "--batch-size", "2",
        "--no-plots", "--no-progress", "--no-stage1", "--transfer", "1", "--restarts", "1"]
"""One restart: these tests are about one study's resume protocol (restarts: test_restarts_...)."""
COMPLETE = (optuna.trial.TrialState.COMPLETE,)


def _run_dir(out: Path, controller: str = "pd") -> Path:
    (run,) = (out / controller / "traj1").iterdir()
    return run


def _study(run_dir: Path) -> optuna.Study:
    cfg = json.loads((run_dir / "config.json").read_text())
    url = cfg["storage"]
    return optuna.load_study(study_name=cfg["study_name"], storage=open_storage(parse_storage(url)))


def test_rerunning_the_same_command_resumes_and_trial_counts_add_up(tmp_path, capsys):
    args = [*TINY, "--trials", "4", "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run_dir(tmp_path)
    assert f"pd on traj1: run {run}: new study, 4 to run (target 4)" in capsys.readouterr().out
    assert main(args) == 0  # --trials is the study's total: a complete study only reports
    assert "complete: 4/4 trials, use --more N to add N trials" in capsys.readouterr().out
    assert len(_study(run).get_trials(states=COMPLETE)) == 4
    assert main([*TINY, "--more", "4", "--out", str(tmp_path)]) == 0
    assert "resumes 4 stored trials, 4 more (target 8)" in capsys.readouterr().out
    assert main([*TINY, "--more", "4", "--out", str(tmp_path), "--resume"]) == 0
    study = _study(run)
    trials = study.get_trials(states=COMPLETE)
    assert [t.number for t in trials] == list(range(12))
    assert [t.user_attrs.get("origin") for t in trials].count("paper:1") == 1  # enqueued once
    assert (run / "command.txt").read_text().count("tune --controller pd") == 4
    for name in ("config.json", "provenance.json", "trials.csv", "best.json", "transfer.json", "study.db"):
        assert (run / name).is_file(), name
    assert len((run / "trials.csv").read_text().splitlines()) == 13
    best = json.loads((run / "best.json").read_text())
    assert best["n_complete"] == 12 and best["objective"] <= best["paper_objective"]
    # --resume of a run that does not exist (another seed count) is an error, and writes nothing.
    assert main([*args[:-2], "--seeds", "2", "--out", str(tmp_path), "--resume"]) == 2
    assert len(list((tmp_path / "pd" / "traj1").iterdir())) == 1


def test_restarts_add_up_per_restart_and_more_restarts_extend_the_run(tmp_path, capsys):
    args = [*TINY[:-2], "--trials", "4", "--out", str(tmp_path)]
    assert main([*args, "--restarts", "2"]) == 0
    run = _run_dir(tmp_path)
    out = capsys.readouterr().out
    assert f"pd on traj1: run {run}: 2 restarts, new study, 8 to run (target 4 per restart)" in out
    assert main([*args, "--restarts", "2"]) == 0
    assert "complete: 8/8 trials, use --more N to add N trials per restart" in capsys.readouterr().out
    assert main([*args, "--restarts", "3"]) == 0  # the same run: restarts are a budget setting
    assert "3 restarts, resumes 8 stored trials, 4 to run (target 4 per restart)" in capsys.readouterr().out
    assert _run_dir(tmp_path) == run
    best = json.loads((run / "best.json").read_text())
    r = best["restarts"]
    assert r["restarts"] == 3 and len(r["held_out"]["values"]) == 3 and r["ran"] == [0, 1, 2]
    assert r["held_out"]["min"] <= best["held_out"]["objective"] <= r["held_out"]["max"]
    assert set(r["gains"]) == set(best["gains"])
    rows = (run / "trials.csv").read_text().splitlines()
    assert rows[0].startswith("restart,number") and len(rows) == 1 + 12
    assert "3 restarts (best: restart" in (run / "summary.md").read_text()


def test_resume_run_dir_keeps_the_runs_trials_and_restarts(tmp_path, capsys):
    """``--resume RUN_DIR`` without a budget continues the run's own (2 restarts x 4 trials),
    not TuneConfig's defaults (which would have run 188 more trials on restart 0 alone)."""
    assert main([*TINY[:-2], "--trials", "4", "--restarts", "2", "--out", str(tmp_path)]) == 0
    run = _run_dir(tmp_path)
    capsys.readouterr()
    assert main(["tune", "--resume", str(run), "--no-progress", "--no-plots"]) == 0
    assert "complete: 8/8 trials, use --more N to add N trials per restart" in capsys.readouterr().out
    assert main(["tune", "--resume", str(run), "--no-progress", "--no-plots", "--restarts", "3"]) == 0
    assert "3 restarts, resumes 8 stored trials, 4 to run (target 4 per restart)" in capsys.readouterr().out


def test_restarts_for_names_a_controllers_restarts_and_the_command_line_replaces_it():
    cfg = TuneConfig(restarts=4, restarts_for={"c3": 8})
    assert cfg.for_controller("c3").restarts == 8 and cfg.for_controller("sli").restarts == 4
    assert load_tune_config().for_controller("c3").restarts == 8  # configs/tuning.yaml
    given = merged_config(TuneOptions(settings={"restarts": 2}), ("c3",))
    assert given.for_controller("c3").restarts == 2 and given.restarts_for == {}
    with pytest.raises(ValueError, match=r"restarts_for.c3 must be an integer >= 1, got 0"):
        TuneConfig(restarts_for={"c3": 0})


def test_a_reloaded_best_json_re_evaluates_to_the_same_objective(tmp_path):
    assert main([*TINY, "--trials", "4", "--seeds", "2", "--out", str(tmp_path)]) == 0
    run = _run_dir(tmp_path)
    best = json.loads((run / "best.json").read_text())
    gains = get_controller("pd").gains(run / "best.json")  # the controller's own gains-file reader
    saved = json.loads((run / "config.json").read_text())["tune"]
    cfg = TuneConfig().replace(**{k: v for k, v in saved.items() if k != "objective"})
    objective = Objective(make_setting("pd", 1, cfg).evaluate, tuple(best["seeds"]), best["T"],
                          ObjectiveConfig(**best["objective_config"]))
    again = objective(np.array([gains]))
    assert again.costs[0] == best["objective"] == best["trial_value"]
    # and through the transfer command
    assert main(["transfer", "--controller", "pd", "--gains", str(run / "best.json"), "--traj", "1",
                 "--T", "2", "--seeds", "2", "--out", str(tmp_path / "tr")]) == 0
    cell = json.loads((tmp_path / "tr" / "transfer.json").read_text())["matrix"]["traj1"]["best.json"]
    assert cell["objective"] == best["objective"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--controller", "xyz"], "unknown controller 'xyz'; allowed: pd, sli, spb, c1, c2, c3, c4, all"),
    (["--traj", "7"], "unknown trajectory '7'; allowed: 1, 2, 3"),
    (["--storage", "mongodb://h/db"], "malformed --storage 'mongodb://h/db'"),
    (["--storage", "postgresql+psycopg://nohost"], "allowed forms: sqlite:///PATH.db"),
    (["--bound", "kp1=1:10"], "exclude the paper's gain (paper:1) kp1 = 1500"),
    (["--bound", "kq=1:10"], "unknown gain name(s) in the bounds of controller pd ['kq']"),
    (["--sampler", "bayes"], "unknown sampler 'bayes'; allowed: tpe, cma, cmaes, random, de"),
    (["--workers", "2", "--storage", "sqlite:///x.db", "--sampler", "tpe"],
     "--workers 2 needs a journal or postgresql storage"),
    (["--workers", "2"], "sampler 'cma' with workers=2 needs restarts >= 2 (each worker runs whole"),
    (["--storage", "postgresql+psycopg://u@localhost:5432/db"],
     "--sampler cma keeps each restart's CMA-ES state in one process"),
    (["--core", "simd"], "argument --core: invalid choice: 'simd'"),
    (["--set", "plant.kk=5"], "--set: unknown scenario field 'plant.kk'; allowed: plant.m2"),
    (["--set", "sim.T=5"], "--set 'sim.T=5': sim.T is set by --T on this command"),
])
def test_bad_input_exits_2_naming_the_value_and_what_is_allowed(tmp_path, capsys, argv, needle):
    base = [a for a in TINY]
    for flag, value in zip(argv[::2], argv[1::2]):
        if flag in base:
            base[base.index(flag) + 1] = value
        else:
            base += [flag, value]
    assert main([*base, "--trials", "2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "pd").exists()


def test_the_core_runs_the_study_and_is_recorded(tmp_path):
    """--core exact continues the scalar study with the same values; --core fast is its own study,
    recorded in config.json, and scores the same gains within a few per cent."""
    args = [*TINY, "--trials", "2"]
    assert main([*args, "--core", "scalar", "--out", str(tmp_path / "s")]) == 0
    assert main([*args, "--core", "exact", "--out", str(tmp_path / "e")]) == 0
    assert main([*args, "--core", "fast", "--out", str(tmp_path / "f")]) == 0
    runs = {k: _run_dir(tmp_path / k) for k in "sef"}
    assert runs["s"].name == runs["e"].name != runs["f"].name
    cfg = {k: json.loads((r / "config.json").read_text()) for k, r in runs.items()}
    assert [cfg[k]["tune"]["core"] for k in "sef"] == ["scalar", "exact", "fast"]
    assert [cfg[k]["setting"]["core"] for k in "sef"] == ["scalar", "exact", "fast"]
    values = {k: [t.value for t in _study(r).get_trials(states=COMPLETE)] for k, r in runs.items()}
    assert values["s"] == values["e"]  # bit-identical cores
    first = {k: _study(r).trials[0] for k, r in runs.items()}  # the enqueued paper gains, in every study
    assert first["s"].params == first["f"].params and first["f"].user_attrs["origin"] == "paper:1"
    assert first["f"].value != first["s"].value
    assert first["f"].value == pytest.approx(first["s"].value, rel=0.05)


def test_a_gains_file_of_another_controller_exits_2(tmp_path, capsys):
    path = tmp_path / "pd.json"
    path.write_text(json.dumps({"controller": "pd", "gains": {"kp1": 1500, "kp2": 250, "kd1": 30, "kd2": 5}}))
    assert main(["transfer", "--controller", "sli", "--gains", str(path), "--T", "2"]) == 2
    assert "the gains are for controller 'pd', not 'sli'" in capsys.readouterr().err


def test_two_journal_workers_share_one_study_without_duplicates(tmp_path):
    args = [*TINY, "--sampler", "tpe", "--trials", "8", "--workers", "2", "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run_dir(tmp_path)
    assert (run / "journal.log").is_file() and not (run / "study.db").exists()
    trials = _study(run).get_trials(states=COMPLETE)
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(trials) == 8 and len(workers) == 2 and f":{os.getpid()}" not in " ".join(workers)
    # Rerun in this process: the run keeps its journal, and the counts add up.
    assert main([*args[:-6], "--more", "4", "--out", str(tmp_path)]) == 0
    trials = _study(run).get_trials(states=COMPLETE)
    numbers = [t.number for t in trials]
    assert sorted(numbers) == list(range(12)) and len(set(numbers)) == 12


def _env() -> dict[str, str]:
    root = str(ROOT)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}


def _studies(run_dir: Path, restarts: int) -> list[optuna.Study]:
    """Every restart's study of a run (restart 0 is the run's study name, r >= 1 ``<name>:r<r>``)."""
    cfg = json.loads((run_dir / "config.json").read_text())
    storage = open_storage(parse_storage(cfg["storage"]))
    names = [cfg["study_name"], *(f"{cfg['study_name']}:r{r}" for r in range(1, restarts))]
    return [optuna.load_study(study_name=n, storage=storage) for n in names]


@pytest.mark.parametrize("restarts", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_sigkill_then_rerun_loses_no_completed_trial(tmp_path, restarts):
    """SIGKILL while the engine writes rounds in the background: every told trial of every
    restart survives, the rerun adds exactly its budget to each, nothing stays RUNNING."""
    args = [*TINY[:-2], "--restarts", str(restarts), "--trials", "1000", "--out", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "capri_gym.cli", *args], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            runs = list((tmp_path / "pd" / "traj1").glob("*/study.db"))
            if runs and (runs[0].parent / "config.json").is_file():
                try:
                    done = [len(s.get_trials(states=COMPLETE)) for s in _studies(runs[0].parent, restarts)]
                    if min(done) >= 6:
                        break
                except KeyError:  # a restart's study is not created yet
                    continue
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    run = _run_dir(tmp_path)
    before = [{t.number: (t.value, t.params) for t in s.get_trials(states=COMPLETE)}
              for s in _studies(run, restarts)]
    assert min(len(b) for b in before) >= 6
    assert main([*args[:-4], "--more", "4", "--out", str(tmp_path)]) == 0
    for study, kept in zip(_studies(run, restarts), before):
        after = {t.number: (t.value, t.params) for t in study.get_trials(states=COMPLETE)}
        assert all(after[n] == kept[n] for n in kept)
        assert len(after) == len(kept) + 4
        assert not study.get_trials(states=(optuna.trial.TrialState.RUNNING,))
        for t in study.get_trials(states=(optuna.trial.TrialState.FAIL,)):  # killed mid-batch: re-queued
            assert not t.params or any(r.user_attrs.get("retry_of") == t.number for r in study.trials)


def test_an_interrupted_run_says_what_it_saved_and_a_rerun_completes_it(tmp_path, capsys, monkeypatch):
    """Issue 13 item 12: Ctrl-C keeps the told trials and says how to go on; the rerun of the
    same command runs only the missing ones."""
    import tuning.tune
    from tuning.engine import Budget

    real = tuning.tune.run_study

    def interrupted(job, budget, *a, **k):
        real(job, Budget(2), *a, **k)
        raise KeyboardInterrupt

    args = [*TINY, "--trials", "6", "--out", str(tmp_path)]
    monkeypatch.setattr(tuning.tune, "run_study", interrupted)
    assert main(args) == 130
    run = _run_dir(tmp_path)
    err = capsys.readouterr().err
    assert f"interrupted: 2 trials saved in {run}; rerun the same command to resume" in err
    monkeypatch.setattr(tuning.tune, "run_study", real)
    assert main(args) == 0
    assert "resumes 2 stored trials, 4 to run (target 6)" in capsys.readouterr().out
    assert len(_study(run).get_trials(states=COMPLETE)) == 6


def test_tune_all_writes_one_summary_table(tmp_path):
    args = ["tune", "--controller", "all", "--traj", "1", "--T", "1", "--seeds", "1", "--batch-size", "2",
            "--trials", "2", "--no-plots", "--no-progress", "--no-stage1", "--transfer", "1",
            "--core", "scalar", "--out", str(tmp_path)]  # the table, not the core: no lane kernel x 7
    assert main(args) == 0
    text = (tmp_path / "all" / "traj1" / "summary.md").read_text()
    for name in ("pd", "sli", "spb", "c1", "c2", "c3", "c4"):
        assert f"| {name} |" in text
    assert "restarts: held-out min / median / max (max/min)" in text  # every tuned figure's spread
    c3 = next(line for line in text.splitlines() if line.startswith("| c3 |"))
    assert "| 8: " in c3  # configs/tuning.yaml: restarts_for c3
    summary = json.loads((tmp_path / "all" / "traj1" / "summary.json").read_text())
    assert summary["provenance"]["git"]
    assert set(summary["runs"]) == {"pd", "sli", "spb", "c1", "c2", "c3", "c4"}


def test_stage1_retune_and_a_user_trajectory_fill_the_transfer_matrix(tmp_path):
    from capri_gym.config import config_dir

    user = config_dir() / "trajectory_example.yaml"
    args = ["tune", "--controller", "pd", "--T", "2", "--seeds", "1", "--trials", "3", "--batch-size", "3",
            "--retune", "--transfer", "1", "--transfer", "2", "--transfer", str(user), "--no-plots",
            "--no-progress", "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run_dir(tmp_path)
    stage1 = json.loads((run / "config.json").read_text())["stage1"]
    assert stage1["supported"] and set(stage1["achieved_poles"]) == set(stage1["target_poles"])
    assert [t.user_attrs["origin"] for t in _study(run).trials[:2]] == ["stage1", "paper:1"]
    transfer = json.loads((run / "transfer.json").read_text())
    matrix = transfer["matrix"]
    assert set(matrix["traj2"]) == {"tuned", "paper:1", "paper", "retuned"}
    assert set(matrix["traj-trajectory_example"]) == {"tuned", "paper:1", "retuned"}
    sub = Path(transfer["retune_runs"]["traj2"])
    origins = [t.user_attrs.get("origin") for t in _study(sub).trials]
    assert origins[:3] == ["stage1", "paper:2", "tuned:traj1"]


def test_set_tunes_on_the_scenario_as_set_and_is_its_own_study(tmp_path, capsys):
    """``--set plant.k=20``: the run's scenario (its plant and the controller's belief) has
    k = 20, the config records it, the run id differs; without it the id is the old one."""
    cfg = load_tune_config().replace(T=2.0)
    setting = make_setting("pd", 1, cfg.replace(scenario={"plant.k": 20.0}))
    assert setting.scenario.plant.k == 20.0 and setting.scenario.belief_params.k == 20.0
    assert setting.controller.belief.k == 20.0
    assert make_setting("pd", 1, cfg).scenario.plant.k == 50.0
    assert cfg.replace(scenario={}).run_id("pd", 1) == cfg.run_id("pd", 1)
    assert cfg.replace(scenario={"plant.k": 20.0}).run_id("pd", 1) != cfg.run_id("pd", 1)
    assert main([*TINY, "--trials", "2", "--set", "plant.k=20", "--out", str(tmp_path)]) == 0
    saved = json.loads((_run_dir(tmp_path) / "config.json").read_text())
    assert saved["tune"]["scenario"] == {"plant.k": 20}
    assert saved["setting"]["plant_params"]["k"] == 20 == saved["setting"]["belief_params"]["k"]
    with pytest.raises(ValueError, match="trajectory is set by --traj"):
        TuneConfig(scenario={"trajectory": 2})
