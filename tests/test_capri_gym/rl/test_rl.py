"""RL baseline: SB3 contract, tiny training and eval, residual = controller, reproducibility."""

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

from capri_gym import rollout, rollout_batch
from capri_gym.env import ENV_ID, CapriArmEnv
from capri_gym.rl import AgentEnv, Residual, RLConfig, agent_act, controller_act, episode_metrics
from capri_gym.rl.features import FEATURE_NAMES, agent_features, n_features

_MISSING = "the rl extra (stable-baselines3, torch) is not installed: pip install -e '.[rl]'"
pytest.importorskip("stable_baselines3", reason=_MISSING)
pytest.importorskip("torch", reason=_MISSING)

from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402

from capri_gym.cli import main  # noqa: E402
from capri_gym.rl import CapriSB3VecEnv, configure_torch, make_model, train  # noqa: E402
from capri_gym.rl.evaluate import deterministic_actions  # noqa: E402

SHORT = 0.3  # s


def _c4() -> Residual:
    return Residual.resolve("c4", "paper", 1)


# ---- SB3 contract ---------------------------------------------------------------------------
@pytest.mark.parametrize("residual", [None, "c4"])
def test_sb3_check_env_passes_on_the_env_and_the_agent_wrapper(residual):
    check_env(gym.make(ENV_ID, episode_length=SHORT).unwrapped, warn=True)
    env = AgentEnv(gym.make(ENV_ID, episode_length=SHORT), Residual.resolve(residual) if residual else None)
    check_env(env, warn=True)
    assert env.observation_space.shape == (n_features(residual is not None),)


def test_features_scale_the_observation_and_add_the_errors():
    obs = np.zeros((1, 18), dtype=np.float32)
    obs[0, 1], obs[0, 11], obs[0, 8] = 0.25, 0.2, 50.0  # p12m, p12d, p11d''
    f = dict(zip(FEATURE_NAMES, agent_features(obs)[0]))
    assert f["p12m"] == pytest.approx(0.25) and f["p11d''"] == pytest.approx(0.5)
    assert f["e12m"] == pytest.approx((0.25 - 0.2) / 0.1) and f["defl"] == pytest.approx(-2.5)
    assert np.all(np.abs(agent_features(np.full((2, 18), 1e9, np.float32))) <= 100.0)


# ---- residual: a zero residual is the controller -----------------------------------------------
def test_zero_residual_reproduces_the_controller_bit_for_bit_in_the_single_env():
    env = AgentEnv(gym.make(ENV_ID, trajectory=1, artefacts="paper", episode_length=1.0), _c4())
    env.reset(seed=3)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        done = term or trunc
    ref = rollout("c4", traj=1, gains="paper", seed=3, artefacts="paper", T=1.0)
    lanes = env.unwrapped.lanes
    np.testing.assert_array_equal(lanes.err[0][:, :2], ref.e)
    np.testing.assert_array_equal(lanes.cmd[0], ref.ic)
    assert (info["metrics"]["err1"], info["metrics"]["err2"]) == (ref.metrics["err1"], ref.metrics["err2"])


def test_untrained_residual_agents_start_as_the_controller_over_20_s():
    configure_torch()
    ctrl = episode_metrics(controller_act("c4", "paper"), 1, [0, 1])
    batch = rollout_batch("c4", "paper", 1, np.array([0, 1]), artefacts="paper")
    for c, e1, e2 in zip(ctrl, batch.metrics["err1"], batch.metrics["err2"]):
        assert (c["err1"], c["err2"]) == (e1, e2)
    short = episode_metrics(controller_act("c4", "paper"), 1, [0, 1], episode_length=1.0)
    for algo in ("sac", "td3", "ppo"):  # the actor's output layer is zeroed
        cfg = RLConfig(algo=algo, timesteps=100, residual=_c4(), episode_length=SHORT)
        model = make_model(cfg, CapriSB3VecEnv(cfg.n_envs, cfg.env_kwargs(), cfg.residual))
        length, ref = (20.0, ctrl) if algo == "sac" else (1.0, short)
        agent = episode_metrics(agent_act(model, cfg.residual), 1, [0, 1], episode_length=length)
        assert [(a["err1"], a["err2"]) for a in agent] == [(c["err1"], c["err2"]) for c in ref], algo


def test_residual_adds_the_scaled_clipped_action_to_the_controller_command():
    env = AgentEnv(gym.make(ENV_ID, episode_length=SHORT), Residual.resolve("pd", scale=0.2))
    env.reset(seed=0)
    base = env.interface._base[0].copy()
    _, _, _, _, info = env.step(np.array([0.5, -3.0], dtype=np.float32))
    np.testing.assert_array_equal(info["action_env"], base + 0.2 * np.array([0.5, -1.0]))


def test_cost_cap_bounds_each_tracking_term_of_the_training_reward():
    env = AgentEnv(CapriArmEnv(episode_length=SHORT, x0=[3.0, -3.0, -3.0, 0, 0, 0]), None, cost_cap=2.5)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["reward_e11"] < -50 and info["reward_e12"] < -50
    assert reward == -5.0 + info["reward_input"]
    venv = CapriSB3VecEnv(2, {"episode_length": SHORT, "x0": [3.0, -3.0, -3.0, 0, 0, 0]}, cost_cap=2.5)
    venv.reset()
    assert np.all(venv.step(np.zeros((2, 2)))[1] == np.float32(-5.0))


# ---- the SB3 vector adapter ---------------------------------------------------------------------
def test_native_adapter_lanes_equal_single_agent_envs_across_autoresets():
    n, steps = 3, 250  # episodes of 100 steps: two autoresets
    venv = CapriSB3VecEnv(n, {"episode_length": 0.1}, _c4())
    venv.seed(5)
    obs = venv.reset()
    singles = [AgentEnv(CapriArmEnv(episode_length=0.1), _c4()) for _ in range(n)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=5 + i)
        np.testing.assert_array_equal(obs[i], o)
    for k in range(steps):
        obs, rew, dones, infos = venv.step(actions[k])
        for i, env in enumerate(singles):
            o, r, term, trunc, info = env.step(actions[k, i])
            assert np.float32(r) == rew[i] and dones[i] == (term or trunc)
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == trunc
                assert infos[i]["metrics"]["err2"] == info["metrics"]["err2"]
                # the lane's next run seed comes from its own generator, like a single env's reset()
                o, _ = env.reset(seed=int(venv.venv.lanes.run_seeds[i]))
            np.testing.assert_array_equal(obs[i], o)


def test_fast_deterministic_actions_equal_sb3_predict():
    configure_torch()
    for algo in ("sac", "td3", "ppo"):
        cfg = RLConfig(algo=algo, timesteps=100, episode_length=SHORT)
        model = make_model(cfg, CapriSB3VecEnv(cfg.n_envs, cfg.env_kwargs()))
        feats = np.random.default_rng(1).normal(size=(20, 4, 23)).astype(np.float32)
        act = deterministic_actions(model)
        for f in feats:
            np.testing.assert_array_equal(act(f), model.predict(f, deterministic=True)[0])


# ---- training, saving, eval ---------------------------------------------------------------------
def test_sac_mlp_policy_trains_on_the_agent_env_for_a_tiny_budget():
    configure_torch()
    env = AgentEnv(gym.make(ENV_ID, episode_length=0.05))
    model = SAC("MlpPolicy", env, learning_starts=50, batch_size=32, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})
    model.learn(200)
    assert model.num_timesteps == 200 and model.replay_buffer.size() == 200


def _tiny(tmp_path, name, **kw):
    cfg = RLConfig(algo="sac", timesteps=300, episode_length=0.05, eval_seeds=0, net_arch=(16, 16),
                   hyperparams={"batch_size": 32}, **kw)
    return cfg, train(cfg, tmp_path / name, argv=["test"], log=lambda s: None)


def test_capri_rl_train_eval_and_compare_write_the_run_the_matrix_and_the_table(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["rl", "train", "--algo", "sac", "--timesteps", "200", "--episode-length", "0.05",
                 "--eval-seeds", "0", "--net", "16,16", "--hyper", "batch_size=32",
                 "--residual", "c4", "--out", str(out)]) == 0
    for name in ("model.zip", "config.json", "command.txt", "provenance.json", "episodes.csv",
                 "evals.csv", "curve.png", "summary.json"):
        assert (out / name).is_file(), name
    config = RLConfig.from_dict(json.loads((out / "config.json").read_text()))
    assert config.residual.controller == "c4" and config.timesteps == 200
    assert json.loads((out / "provenance.json").read_text())["rl_versions"]["torch"]
    with (out / "episodes.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 4  # 200 steps / 50-step episodes
    capsys.readouterr()
    assert main(["rl", "eval", str(out / "model.zip"), "--traj", "1", "--seeds", "2"]) == 0
    text = capsys.readouterr().out
    assert "err2" in text and "wrote" in text
    matrix = json.loads((out / "eval.json").read_text())["matrix"]
    assert set(matrix) == {"1"} and matrix["1"]["summary"]["n"] == 2
    for run in matrix["1"]["runs"]:
        assert {"err1", "err2", "ic_peak2", "ic_rms2", "chattering2", "sat_frac2", "failed"} <= set(run)
        assert run["failed"] == 0 and run["t_end"] == 20.0  # a barely trained residual on C4 tracks
    best = tmp_path / "tuned" / "pd" / "traj1" / "run-x" / "best.json"
    best.parent.mkdir(parents=True)
    best.write_text(json.dumps({"controller": "pd", "gains": {"kp1": 1500, "kp2": 250, "kd1": 30,
                                                              "kd2": 5}}))
    cmp_dir = tmp_path / "cmp"
    assert main(["rl", "compare", str(out), "--controllers", "pd", "sli", "--traj", "1", "--seeds", "2",
                 "--tuned-root", str(tmp_path / "tuned"), "--out", str(cmp_dir)]) == 0
    readme = (cmp_dir / "README.md").read_text()
    assert "PD tuned gains (run-x)" in readme and "SLI tuned gains | - | not tuned" in readme
    rows = {r["policy"]: r for r in json.loads((cmp_dir / "comparison.json").read_text())["rows"]}
    assert rows["PD tuned gains (run-x)"]["matrix"] == rows["PD paper gains"]["matrix"]  # same gains
    base = rows["C4 frozen base gains of the residual agents"]["matrix"]["1"]["runs"]
    agent = [r for r in rows.values() if r["kind"] == "agent"][0]
    assert agent["matrix"] == matrix  # reused from the run's eval.json
    assert len(base) == 2 and (cmp_dir / "comparison.csv").read_text().count("\n") == 6  # header + 5 rows


def _policy_outputs(run_dir):
    model = SAC.load(run_dir / "model.zip", device="cpu")
    feats = np.random.default_rng(0).normal(size=(16, 23)).astype(np.float32)
    return deterministic_actions(model)(feats)


def test_training_is_reproducible_for_a_fixed_seed(tmp_path):
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        _tiny(tmp_path, name, seed=seed)
    curve = {name: (tmp_path / name / "episodes.csv").read_text() for name in "abc"}
    assert curve["a"] == curve["b"] and curve["a"].count("\n") == 7  # header + 6 episodes
    assert curve["c"] != curve["a"]
    np.testing.assert_array_equal(_policy_outputs(tmp_path / "a"), _policy_outputs(tmp_path / "b"))
    assert not np.array_equal(_policy_outputs(tmp_path / "a"), _policy_outputs(tmp_path / "c"))


# ---- configuration and CLI errors ---------------------------------------------------------------
def test_config_round_trip_and_strict_keys():
    cfg = RLConfig(algo="ppo", residual=_c4(), hyperparams={"n_steps": 64})
    assert RLConfig.from_dict(cfg.to_dict()) == cfg and cfg.n_envs == 8
    with pytest.raises(ValueError, match="unknown"):
        RLConfig.from_dict({**cfg.to_dict(), "lr": 1})
    with pytest.raises(ValueError, match="hyperparameter"):
        RLConfig(algo="sac", hyperparams={"n_steps": 64})
    with pytest.raises(ValueError, match="algo"):
        RLConfig(algo="dqn")


@pytest.mark.parametrize("argv", [
    ["rl", "train", "--algo", "dqn"],
    ["rl", "train", "--algo", "sac", "--residual", "nope"],
    ["rl", "train", "--algo", "sac", "--hyper", "nope=1"],
    ["rl", "eval", "/nonexistent/run"],
])
def test_cli_mistakes_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "error" in capsys.readouterr().err
