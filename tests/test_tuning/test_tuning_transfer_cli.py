"""``tune --train/--test/--robust/--objectives/--constraint`` end to end on tiny budgets."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from _paths import ROOT

from capri_gym.cli import main

TINY = ["tune", "--controller", "pd", "--T", "2", "--seeds", "1", "--batch-size", "2", "--no-plots",
        "--no-progress", "--no-stage1"]
COMPLETE = (optuna.trial.TrialState.COMPLETE,)


def _run(root: Path) -> Path:
    (config,) = root.glob("pd/*/*/config.json")
    return config.parent


def _study(run: Path) -> optuna.Study:
    config = json.loads((run / "config.json").read_text())
    return optuna.load_study(study_name=config["study_name"], storage=f"sqlite:///{run / 'study.db'}")


def test_train_one_is_the_plain_traj_run(tmp_path, capsys):
    for flag, out in (("--train", "a"), ("--traj", "b")):
        assert main([*TINY, flag, "1", "--trials", "2", "--transfer", "1", "--out", str(tmp_path / out)]) == 0
    a, b = _run(tmp_path / "a"), _run(tmp_path / "b")
    assert a.relative_to(tmp_path / "a") == b.relative_to(tmp_path / "b")
    va = [t.value for t in _study(a).get_trials(states=COMPLETE)]
    assert va == [t.value for t in _study(b).get_trials(states=COMPLETE)]
    assert main([*TINY, "--traj", "1", "--train", "2", "--out", str(tmp_path)]) == 2
    assert "--traj N is --train N: give one of them" in capsys.readouterr().err


def test_family_training_is_reproducible_and_separates_test_columns(tmp_path):
    args = [*TINY, "--train", "family:sines", "--members", "2", "--trials", "4", "--test", "1", "3"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = _run(tmp_path / "a"), _run(tmp_path / "b")
    assert a.name == b.name and a.parent.name == "train-family-sines"
    ca, cb = (json.loads((r / "config.json").read_text()) for r in (a, b))
    assert ca["train_members"] == cb["train_members"]
    assert [m["label"] for m in ca["train_members"]] == ["sines-s0-m0", "sines-s0-m1"]
    va = [(t.params, t.value) for t in _study(a).get_trials(states=COMPLETE)]
    assert va == [(t.params, t.value) for t in _study(b).get_trials(states=COMPLETE)] and len(va) == 4
    transfer = json.loads((a / "transfer.json").read_text())
    assert transfer["columns"] == {"train": ["sines-s0-m0", "sines-s0-m1"], "test": ["traj1", "traj3"]}
    assert set(transfer["matrix"]) == {"sines-s0-m0", "sines-s0-m1", "traj1", "traj3"}
    assert transfer["seeds"] == [1]  # held out: the study ran on seed 0
    gap = transfer["generalisation_gap"]["tuned"]
    base = (transfer["matrix"]["sines-s0-m0"]["tuned"]["objective"]
            + transfer["matrix"]["sines-s0-m1"]["tuned"]["objective"]) / 2
    assert gap["traj3"] == pytest.approx(transfer["matrix"]["traj3"]["tuned"]["objective"] / base)
    best = json.loads((a / "best.json").read_text())
    assert best["paper_label"] == "paper:1" and best["paper_objective"] == pytest.approx(1.0)


def test_robust_and_constraint(tmp_path, capsys):
    args = [*TINY, "--train", "1", "--robust", "--robust-draws", "2", "--constraint", "saturation<=0.01",
            "--trials", "4", "--test", "2", "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run(tmp_path)
    config = json.loads((run / "config.json").read_text())
    assert config["objective"]["draws"] == 2 and config["objective"]["constraints"] == ["saturation<=0.01"]
    study = _study(run)
    for t in study.get_trials(states=COMPLETE):
        assert len(t.user_attrs["criteria"]["constraints"]) == 1
        assert t.user_attrs["criteria"]["n_lanes"] == 2  # 2 draws x 1 seed
        stored = [v for k, v in sorted(t.system_attrs.items()) if k.startswith("constraints")]
        stored = stored[0] if len(stored) == 1 and isinstance(stored[0], list) else stored  # optuna 4 / 5
        assert stored == t.user_attrs["criteria"]["constraints"]
    best = json.loads((run / "best.json").read_text())
    assert "feasible" in best["rule"] or "violation" in best["rule"]
    capsys.readouterr()
    assert main([*TINY, "--constraint", "saturation=0.01", "--out", str(tmp_path)]) == 2
    assert "allowed: METRIC<=VALUE" in capsys.readouterr().err
    assert main([*TINY, "--sampler", "cmaes", "--objectives", "tracking,effort", "--out", str(tmp_path)]) == 2
    assert "allowed with --objectives/--constraint: tpe, nsga2, random" in capsys.readouterr().err


def _env() -> dict:
    import os

    root = str(ROOT)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}


def test_multi_objective_study_resumes_after_sigkill(tmp_path):
    args = [*TINY, "--train", "1", "--objectives", "tracking,chattering", "--test", "1", "--trials", "1000",
            "--out", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "capri_gym.cli", *args], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            runs = list(tmp_path.glob("pd/*/*/config.json"))
            if runs and (runs[0].parent / "study.db").is_file():
                try:
                    if len(_study(runs[0].parent).get_trials(states=COMPLETE)) >= 6:
                        break
                except KeyError:
                    continue
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    run = _run(tmp_path)
    before = {t.number: (t.values, t.params) for t in _study(run).get_trials(states=COMPLETE)}
    assert len(before) >= 6 and all(len(v) == 2 for v, _ in before.values())
    assert main([*args[:-4], "--more", "4", "--out", str(tmp_path)]) == 0  # --trials is the total
    study = _study(run)
    after = {t.number: (t.values, t.params) for t in study.get_trials(states=COMPLETE)}
    assert all(after[n] == before[n] for n in before)
    assert len(after) == len(before) + 4
    best = json.loads((run / "best.json").read_text())
    assert set(best["objectives"]) == {"tracking", "chattering"}
    with (run / "pareto.csv").open() as fh:
        front = list(csv.DictReader(fh))
    assert front and {"number", "tracking", "chattering"} <= set(front[0])
    assert int(best["trial"]) in {int(r["number"]) for r in front}


def test_resume_run_dir_of_a_multi_objective_transfer_run(tmp_path):
    args = [*TINY, "--train", "1", "2", "--objectives", "tracking,effort", "--test", "3", "--trials", "2",
            "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run(tmp_path)
    assert run.parent.name == "train-1+2"
    assert main(["tune", "--resume", str(run), "--trials", "4", "--no-progress"]) == 0  # the total
    study = _study(run)
    assert len(study.get_trials(states=COMPLETE)) == 4 and len(study.directions) == 2
    assert len(list(tmp_path.glob("pd/*/*/config.json"))) == 1


def test_transfer_set_evaluates_on_the_scenario_as_set(tmp_path, capsys):
    base = ["transfer", "--controller", "pd", "--gains", "paper:1", "--traj", "1", "--T", "2", "--seeds", "1"]
    out = {}
    for name, extra in (("rig", []), ("soft", ["--set", "plant.k=20"])):
        assert main([*base, *extra, "--out", str(tmp_path / name)]) == 0
        data = json.loads((tmp_path / name / "transfer.json").read_text())
        out[name] = data
    assert out["soft"]["config"]["scenario"] == {"plant.k": 20}
    assert json.dumps(out["soft"]["matrix"]) != json.dumps(out["rig"]["matrix"])
    assert main([*base, "--set", "plant.k=0"]) == 2
    assert "PlantParams.k must be > 0" in capsys.readouterr().err


def test_a_test_family_draws_members_no_study_trained_on(tmp_path, capsys):
    args = [*TINY, "--train", "family:sines", "--members", "2", "--trials", "2",
            "--test", "1", "family:sines"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    transfer = json.loads((_run(tmp_path / "a") / "transfer.json").read_text())
    assert transfer["columns"] == {"train": ["sines-s0-m0", "sines-s0-m1"],
                                   "test": ["traj1", "sines-s1-m0", "sines-s1-m1"]}
    assert main([*args, "--test-family-seed", "7", "--out", str(tmp_path / "b")]) == 0
    transfer = json.loads((_run(tmp_path / "b") / "transfer.json").read_text())
    assert transfer["columns"]["test"] == ["traj1", "sines-s7-m0", "sines-s7-m1"]
    # An unknown --test item stops before the study runs: nothing is written.
    bad = [*TINY, "--train", "1", "--trials", "2", "--test", "family:waves", "--out", str(tmp_path / "c")]
    assert main(bad) == 2
    assert "waves" in capsys.readouterr().err and not list((tmp_path / "c").rglob("study.db"))


def test_a_front_point_picked_as_gains_and_every_front_point_on_the_test_columns(tmp_path, capsys):
    args = [*TINY, "--train", "1", "--objectives", "tracking,effort", "--test", "2", "--trials", "6",
            "--out", str(tmp_path)]
    assert main(args) == 0
    run = _run(tmp_path)
    with (run / "pareto.csv").open() as fh:
        front = list(csv.DictReader(fh))
    fronts = json.loads((run / "front.json").read_text())
    assert set(fronts["matrix"]["traj2"]) >= {f"front:{i}" for i in range(len(front))}
    header = (run / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == ["restart", "number", "state", "value", "tracking", "effort"]
    assert "Pareto front" in (run / "summary.md").read_text()
    capsys.readouterr()
    assert main(["tune", "--resume", str(run), "--more", "0", "--no-progress", "--pick", "0"]) == 0
    picked = json.loads((run / "pick-0.json").read_text())
    assert picked["controller"] == "pd" and picked["trial"] == int(front[0]["number"])
    assert picked["gains"] == {k.removeprefix("gain_"): float(v) for k, v in front[0].items()
                               if k.startswith("gain_")}
    assert main(["transfer", "--controller", "pd", "--gains", str(run / "pick-0.json"), "--traj", "1",
                 "--T", "2", "--seeds", "1"]) == 0  # a gains file every command reads
    assert main(["tune", "--resume", str(run), "--more", "0", "--no-progress", "--pick", "knee"]) == 0
    assert (run / "pick-knee.json").is_file()
    assert main(["tune", "--resume", str(run), "--more", "0", "--no-progress", "--pick", "99"]) == 2
    assert "the front has rows 0-" in capsys.readouterr().err
