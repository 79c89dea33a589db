"""Seed sets and the rungs: protocols, rliable's IQM and profiles, the baselines report, the
seed-set leaderboard row (issue 26)."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from capri_gym.rl.rungs import RungProtocol, rung_protocol
from capri_gym.rl.stats import iqm_interval, log_scores, profile

_MISSING = "the rl extra (stable-baselines3, torch, rliable) is not installed: pip install -e '.[rl]'"
pytest.importorskip("stable_baselines3", reason=_MISSING)
pytest.importorskip("rliable", reason=_MISSING)

from capri_gym.cli import main  # noqa: E402
from capri_gym.rl import baselines  # noqa: E402


def test_rung_protocols_follow_the_variants_and_name_bad_rungs():
    assert rung_protocol("CapriArm-Transfer-v0").trajs == (2, 3)
    assert rung_protocol("capri_gym/CapriArm-Rig-v0").trajs == (1, 2, 3)
    random = rung_protocol("CapriArm-Random-v0")
    assert random.env_kwargs()["x0_spread"] == (0.05, 0.0) and "trajectory" not in random.env_kwargs()
    assert random.env_kwargs(controller=True)["action_repeat"] == 1
    assert random.env_kwargs()["action_repeat"] == 5
    with pytest.raises(ValueError, match="allowed: CapriArm-Ideal-v0"):
        rung_protocol("CapriArm-v0")


def test_iqm_is_the_quartile_trimmed_mean_with_an_interval_around_it():
    rng = np.random.default_rng(3)
    matrix = rng.normal(size=(5, 12))
    iqm, lo, hi = iqm_interval(matrix, reps=2000)
    assert iqm == pytest.approx(stats.trim_mean(matrix.ravel(), 0.25))
    assert lo < iqm < hi
    assert iqm_interval(matrix, reps=2000) == (iqm, lo, hi)  # seeded: a report reruns to the digit
    np.random.seed(5)  # noqa: NPY002 (the global generator is left as it was)
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    iqm_interval(matrix, reps=200)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    one = matrix[:1]  # one deterministic run: nothing to resample within an episode
    point, lo1, hi1 = iqm_interval(one, reps=500)
    assert lo1 == pytest.approx(point) and hi1 == pytest.approx(point)


def test_profile_counts_the_episodes_at_or_below_tau():
    scores = np.array([[0.01, 1.0, 100.0, 1e4], [0.1, 1.0, 10.0, 2e4]])
    taus = np.array([0.01, 1.0, 50.0, 1e4, 3e4])
    curve, band = profile(np.log10(scores), taus, reps=200)
    expected = [np.mean(scores <= t) for t in taus]
    assert curve == pytest.approx(expected)
    assert band.shape == (2, len(taus)) and np.all(band[0] <= curve + 1e-12)


def test_seeds_of_a_set_must_share_their_episodes():
    a = [{"traj": 1, "seed": 1000, "score": 1.0}, {"traj": 2, "seed": 1000, "score": 2.0}]
    assert log_scores([a, a]).shape == (2, 2)
    with pytest.raises(ValueError, match="same episodes"):
        log_scores([a, a[::-1]])


TINY = ["rl", "train", "--algo", "ppo", "--variant", "CapriArm-Ideal-v0", "--timesteps", "256",
        "--n-envs", "4", "--hyper", "n_steps=64", "--hyper", "batch_size=64", "--eval-every", "128",
        "--seeds", "0", "1"]


@pytest.fixture(scope="module")
def seed_set(tmp_path_factory):
    """Two tiny PPO seeds on the Ideal rung (`capri rl train --seeds`)."""
    root = tmp_path_factory.mktemp("sets") / "ppo-ideal"
    assert main([*TINY, "--out", str(root)]) == 0
    return root


def test_seeds_trained_in_parallel_processes_equal_the_sequential_ones(seed_set, tmp_path):
    parallel = tmp_path / "parallel"
    assert main([*TINY, "--workers", "2", "--out", str(parallel)]) == 0
    for seed in ("seed-0", "seed-1"):
        for name in ("episodes.csv", "evals.csv"):
            assert (parallel / seed / name).read_text() == (seed_set / seed / name).read_text(), (seed, name)


def test_train_seeds_writes_one_run_per_seed(seed_set):
    dirs = baselines.seed_dirs(seed_set)
    assert [d.name for d in dirs] == ["seed-0", "seed-1"]
    assert [json.loads((d / "config.json").read_text())["seed"] for d in dirs] == [0, 1]
    assert baselines.find_sets(seed_set.parent) == [seed_set]
    assert baselines.set_rungs(seed_set) == ["CapriArm-Ideal-v0"]


def test_baselines_report_scores_every_seed_once_and_rescores_a_new_model(seed_set, tmp_path, monkeypatch):
    protocol = RungProtocol("CapriArm-Ideal-v0", (1,), (1000,), episode_length=1.0)
    monkeypatch.setattr(baselines, "rung_protocol", lambda rung: protocol)
    out = tmp_path / "report"
    result = baselines.build(seed_set.parent, out, controllers=(("c4", "paper"),), log=lambda s: None)
    rows = {r["policy"]: r for r in result["rungs"]["CapriArm-Ideal-v0"]["rows"]}
    agent, c4 = rows["PPO"], rows["C4 paper gains"]
    assert agent["seeds"] == 2 and agent["episodes"] == 2 and len(agent["seed_scores"]) == 2
    assert agent["iqm_lo"] <= agent["iqm"] <= agent["iqm_hi"]
    assert c4["failed"] == 0 and c4["iqm"] < 1.0  # C4 tracks trajectory 1 on exact sensors
    readme = (out / "README.md").read_text()
    assert "| PPO | 2 |" in readme and "    capri " in readme  # seed 0's command, as typed
    for name in ("baselines.json", "profile-CapriArm-Ideal-v0.png", "curves-CapriArm-Ideal-v0.png"):
        assert (out / name).is_file(), name
    cache = seed_set / "seed-0" / "rung-CapriArm-Ideal-v0.json"
    assert cache.is_file()
    rewritten = baselines.report_only(out, log=lambda s: None)  # from baselines.json, no policy run
    assert (out / "README.md").read_text() == readme
    rung = "CapriArm-Ideal-v0"
    iqms = [[r["iqm"] for r in res["rungs"][rung]["rows"]] for res in (rewritten, result)]
    assert iqms[0] == iqms[1]
    assert "report_provenance" in json.loads((out / "baselines.json").read_text())

    def fail(*args, **kwargs):
        raise AssertionError("a cached seed was scored again")
    monkeypatch.setattr(baselines, "score_on_rung", fail)
    assert baselines.score_seed(seed_set / "seed-0", protocol) == agent["runs"][0]
    stored = json.loads(cache.read_text())
    cache.write_text(json.dumps({**stored, "key": "another model"}))
    with pytest.raises(AssertionError, match="scored again"):
        baselines.score_seed(seed_set / "seed-0", protocol)


def test_score_of_a_seed_set_is_one_row_with_its_seeds_pooled(seed_set, tmp_path, capsys):
    board = tmp_path / "board" / "leaderboard.json"
    assert main(["rl", "score", str(seed_set), "--traj", "1", "--seeds", "1", "--out", str(board)]) == 0
    assert "over 2 seed(s)" in capsys.readouterr().out
    (row,) = json.loads(board.read_text())["rows"]
    assert row["seeds"] == 2 and row["n"] == 8 and len(row["seed_scores"]) == 2  # 2 seeds x 4 perturbations
    assert row["policy"] == "PPO on capri_gym/CapriArm-Ideal-v0 (2 seeds)"
    assert "| 2 |" in board.with_suffix(".md").read_text()
    scores = board.parent / "scores" / "ppo-on-capri-gym-capriarm-ideal-v0--2-seeds.json"
    episodes = json.loads(scores.read_text())
    assert len(episodes["runs"]) == 8


def test_committed_baselines_report_recomputes_from_its_stored_episodes():
    """results/rl/baselines/README.md: every IQM, interval and failure count from the episodes in
    baselines.json (the trained models are run directories, not committed)."""
    root = Path(__file__).resolve().parents[3] / "results" / "rl" / "baselines"
    stored = json.loads((root / "baselines.json").read_text())
    assert baselines.markdown(baselines.recompute(stored)["rungs"]) == (root / "README.md").read_text()


def test_committed_leaderboard_rows_recompute_from_their_stored_episodes():
    """results/rl/leaderboard.json: each row's score, failures and IQM with its interval from its
    episodes in scores/ (a seed set's split into its seeds, in seed order)."""
    from capri_gym.rl.score import iqm_columns, row_slug, score_runs

    root = Path(__file__).resolve().parents[3] / "results" / "rl"
    rows = json.loads((root / "leaderboard.json").read_text())["rows"]
    assert any(r.get("seeds", 1) >= 5 for r in rows)
    for row in rows:
        stored = json.loads((root / "scores" / f"{row_slug(row['policy'])}.json").read_text())
        runs, k = stored["runs"], int(stored.get("seeds", 1))
        n = len(runs) // k
        again = {**score_runs(runs), **iqm_columns([runs[s * n:(s + 1) * n] for s in range(k)])}
        for key in ("score", "failed", "n", "seeds", "iqm", "iqm_lo", "iqm_hi"):
            assert again[key] == row[key], (row["policy"], key)


def test_bad_seed_sets_are_named(tmp_path, capsys):
    assert main(["rl", "train", "--algo", "ppo", "--seeds", "1", "1"]) == 2
    assert "distinct integers" in capsys.readouterr().err
    assert main(["rl", "train", "--algo", "ppo", "--workers", "2"]) == 2
    assert "only with --seeds" in capsys.readouterr().err
    assert main(["rl", "baselines", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["rl", "baselines", str(tmp_path)]) == 2
    assert "no seed sets" in capsys.readouterr().err
    assert main(["rl", "baselines", "--report-only", "--out", str(tmp_path)]) == 2
    assert "no baselines.json" in capsys.readouterr().err
    assert main(["rl", "baselines", str(tmp_path), "--report-only"]) == 2
    assert "give no RUNS" in capsys.readouterr().err
