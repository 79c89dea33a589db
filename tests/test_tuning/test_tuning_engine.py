"""The one tuning engine: restarts batched as lanes, their budget, CMA-ES with IPOP and its
resume, seeds kept apart, the run-directory lock, and that no other module runs a loop.

The cheap problem is a synthetic lane evaluator (no simulation): cost = squared log distance
of the gains to a target, so the checks are about the loop, not the plant.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
from _paths import ROOT
from test_tuning_objective import _Recorder

from capri_gym.controllers import gain_spec
from tuning.config import TuneConfig
from tuning.engine import Budget, Job, prepare_restarts, restart_names, run_job, startup_trials
from tuning.experiments.convergence import budget_rule
from tuning.experiments.studies.cells import tune_seeds_for
from tuning.objective import Objective, ObjectiveConfig
from tuning.space import SearchSpace
from tuning.storage import parse_storage

COMPLETE = (optuna.trial.TrialState.COMPLETE,)
PAPER = gain_spec("sli").paper_values(1)


def _problem(tmp_path: Path, sampler: str, restarts: int, name: str = "engine", batch: int = 4,
             trials: int | None = None, sigma0: float = 0.25) -> tuple[Job, _Recorder]:
    space = SearchSpace.from_spec(gain_spec("sli"))
    rec = _Recorder(PAPER * np.array([1.3, 0.7, 1.1, 0.9]))
    obj = Objective(rec, (0, 1), 20.0, ObjectiveConfig(input=0, chattering=0, saturation=0))
    job = Job(obj, space, parse_storage(f"sqlite:///{tmp_path / 's.db'}"), name, sampler, 0, batch_size=batch,
              restarts=restarts, trials=trials, sigma0=sigma0)
    prepare_restarts(job.open(), name, space, [("paper:1", PAPER)], 1, restarts)
    return job, rec


def _studies(job: Job) -> list[optuna.Study]:
    return [optuna.load_study(study_name=n, storage=job.open()) for n in job.study_names()]


@pytest.mark.parametrize("sampler", ["tpe", "cma", "random"])
def test_restarts_run_together_each_to_its_own_budget_with_its_own_seed(sampler, tmp_path):
    job, rec = _problem(tmp_path, sampler, restarts=3, batch=8)
    assert run_job(job, Budget(trials=24)) == 72
    studies = _studies(job)
    names = ["engine", "engine:r1", "engine:r2"]
    assert [s.study_name for s in studies] == restart_names("engine", 3) == names
    for s in studies:
        done = s.get_trials(states=COMPLETE)
        assert len(done) == 24 and done[0].user_attrs["origin"] == "paper:1"  # each starts from the paper's
    # one call per round holds every restart's batch (3 restarts x up to 8 trials x 2 seeds)
    assert max(len(seeds) for _, seeds in rec.calls) == 3 * 8 * 2
    later = [tuple(s.get_trials(states=COMPLETE)[-1].params.values()) for s in studies]
    assert len(set(later)) == 3  # independent sampler seeds: the restarts differ
    # a per-restart budget: a restart added later catches up alone
    assert run_job(job, Budget(trials=(0, 4, 0))) == 4
    assert [len(s.get_trials(states=COMPLETE)) for s in _studies(job)] == [24, 28, 24]


def test_cma_converges_on_the_cheap_problem_and_resumes_as_if_never_stopped(tmp_path):
    # its optimum lies near the start gains: a small first step (unit-cube coordinates)
    a, b, c = (_problem(tmp_path / k, "cma", restarts=1, batch=8, sigma0=0.05)[0] for k in "abc")
    assert run_job(a, Budget(trials=161)) == 161
    # b stops at a generation's end (1 enqueued trial + 10 generations of 8): its resumed run
    # repeats the straight run trial for trial, the optimiser's generator included. Not to the
    # bit: cmaes pickles the covariance as its upper triangle, which symmetrises it (1e-15)
    assert run_job(b, Budget(trials=81)) == 81
    assert run_job(b, Budget(trials=80)) == 80
    ta, tb = (_studies(j)[0].get_trials(states=COMPLETE) for j in (a, b))
    np.testing.assert_allclose([list(t.params.values()) for t in tb], [list(t.params.values()) for t in ta],
                               rtol=1e-9)
    assert _studies(a)[0].best_value < 0.1 * ta[0].value  # far below the paper's gains, which start it
    # c stops inside a generation: the part is recorded but not told, the resumed lane asks a
    # whole generation from there (so it departs from the straight run) and converges as well
    assert run_job(c, Budget(trials=85)) == 85
    assert run_job(c, Budget(trials=76)) == 76
    tc = _studies(c)[0].get_trials(states=COMPLETE)
    np.testing.assert_array_equal([list(t.params.values()) for t in tc[:85]],
                                  [list(t.params.values()) for t in ta[:85]])
    assert _studies(c)[0].best_value < 0.1 * tc[0].value


def test_tpe_start_up_is_sized_to_the_budget():
    assert startup_trials(16, 192) == 16  # the main job as before
    assert startup_trials(8, 16) == 4  # a 16-trial study cell models after 4 trials, not 10
    assert startup_trials(8, None) == 10


def test_budget_rule_picks_where_doubling_gains_under_two_percent():
    n = np.arange(1, 257)
    c = np.vstack([10 + 100 / n, 10 + 90 / n])  # halves its excess with every doubling
    assert budget_rule(c) is None  # 10 + 100/128 -> 10 + 100/256 is still 3.6 %
    flat = np.vstack([np.full(256, 5.0), np.full(256, 5.0)])
    assert budget_rule(flat) == 16
    plateau = flat.copy()
    plateau[:, 100:] = 4.0  # flat from 16 to 64, then 20 % lower: 16 is not converged, 128 is
    assert budget_rule(plateau) == 128


def test_seeds_are_kept_apart():
    cfg = TuneConfig(seeds=4, seed_base=3)
    assert not set(cfg.seed_list) & set(cfg.held_out_seeds)
    assert len(cfg.held_out_seeds) == 4
    assert not set(tune_seeds_for((0, 1, 2, 3), 2)) & {0, 1, 2, 3}
    assert TuneConfig(core="fast").report_core == "exact" and TuneConfig().report_core == "scalar"


def _calls(path: Path, names: set[str]) -> list[str]:
    tree = ast.parse(path.read_text())
    return [f"{path.relative_to(ROOT)}:{n.lineno} .{n.func.attr}()" for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr in names]


def test_no_module_but_the_engine_runs_an_ask_tell_or_optimize_loop():
    names = {"ask", "tell", "optimize", "optimize_de"}
    engine = ROOT / "tuning" / "engine"
    found = [c for pkg in ("tuning", "capri_gym") for p in (ROOT / pkg).rglob("*.py")
             if engine not in p.parents for c in _calls(p, names)]
    # the identification's fit over knobs and registers runs through the engine too
    assert found == [], found
    assert _calls(engine / "loops.py", {"ask", "tell"})  # the check itself sees calls where they are


def _tune(out: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "tuning.commands.tune", "--controller", "pd", "--traj", "1", "--T", "2",
            "--seeds", "1", "--batch-size", "2", "--trials", "24", "--no-plots", "--no-progress",
            "--no-stage1", "--transfer", "1", "--out", str(out)]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_two_processes_started_at_once_on_one_new_run_directory(tmp_path):
    procs = [_tune(tmp_path), _tune(tmp_path)]
    outs = [p.communicate(timeout=600) for p in procs]
    codes = [p.returncode for p in procs]
    for _, err in outs:
        assert "Traceback" not in err
    assert sorted(codes) in ([0, 0], [0, 2])  # the second either found it complete or stopped
    if 2 in codes:
        err = outs[codes.index(2)][1].strip().splitlines()
        assert len(err) == 1 and "is being tuned by" in err[0] and "rerun this command" in err[0]
    (run,) = (tmp_path / "pd" / "traj1").iterdir()
    cfg = json.loads((run / "config.json").read_text())
    study = optuna.load_study(study_name=cfg["study_name"], storage=f"sqlite:///{run / 'study.db'}")
    done = study.get_trials(states=COMPLETE)
    assert len(done) == 24 and len({tuple(t.params.values()) for t in done}) == 24


def test_the_default_budgets_and_sampler_are_the_convergence_rules_answer():
    """configs/tuning.yaml holds what results/tuning/convergence measured, not a guess: the
    rule recomputed from the committed curves gives the committed defaults."""
    import csv

    from tuning.config import load_tune_config
    from tuning.experiments.convergence import defaults

    folder = ROOT / "results" / "tuning" / "convergence"
    data = json.loads((folder / "convergence.json").read_text())
    curves: dict[tuple[str, str], dict[int, list[float]]] = {}
    with (folder / "curves.csv").open() as fh:
        for row in csv.DictReader(fh):
            lane = curves.setdefault((row["controller"], row["sampler"]), {})
            lane.setdefault(int(row["restart"]), []).append(float(row["best_so_far"]))
    results = []
    for r in data["results"]:
        c = np.array([v for _, v in sorted(curves[(r["controller"], r["sampler"])].items())])
        results.append({**r, "curves": c.tolist(), "budget": budget_rule(c)})
    answer = defaults(results)
    assert answer == data["defaults"]
    cfg = load_tune_config()
    assert cfg.budgets == {c: d["budget"] for c, d in answer.items()}
    assert {d["sampler"] for d in answer.values()} == {cfg.sampler}


def test_cma_lane_restarts_with_twice_the_population_when_converged_and_its_state_round_trips():
    from tuning.engine.cma import CmaLane

    lane = CmaLane.start(np.full(3, 0.4), seed=7, sigma0=0.05)
    first = lane.popsize
    for _ in range(400):  # a sphere at 0.3: CMA-ES converges, then IPOP starts run 2
        x = lane.ask(lane.popsize)
        lane.tell(x, np.sum((x - 0.3) ** 2, axis=1))
        if lane.runs == 2:
            break
    assert lane.runs == 2 and lane.popsize == 2 * first
    study = optuna.create_study()
    lane.save(study)
    again = CmaLane.load(study)
    np.testing.assert_array_equal(again.ask(3), lane.ask(3))  # the same generator state
    assert CmaLane.load(optuna.create_study()) is None


def test_a_run_directory_held_by_another_process_stops_a_tune_with_one_line(tmp_path):
    """Deterministic half of the two-process test: the lock is held, the second tune must stop."""
    from tuning.storage import run_lock

    first = _tune(tmp_path)
    out, err = first.communicate(timeout=600)
    assert first.returncode == 0, err[-2000:]
    (run,) = (tmp_path / "pd" / "traj1").iterdir()
    with run_lock(run):
        second = _tune(tmp_path)
        out, err = second.communicate(timeout=600)
    assert second.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"{run} is being tuned by" in lines[0] and "Traceback" not in err


def test_repeat_pools_restart_misses_with_an_interval():
    from tuning.experiments.repeat import misses

    runs = [{"restart_spread": {"values": v}} for v in ([10.0, 10.2, 40.0, 10.1], [10.3, 40.0, 41.0, 10.0])]
    m = misses({"runs": runs})
    assert (m["k"], m["n"], m["restarts"]) == (3, 8, 4)  # 40, 40, 41 are > 5 % above 10.0
    low, high = m["interval"]
    assert low < 3 / 8 < high and 0.05 < low and high < 0.8
    assert m["all_miss"] == pytest.approx((3 / 8) ** 4) and m["all_miss_high"] == pytest.approx(high**4)
