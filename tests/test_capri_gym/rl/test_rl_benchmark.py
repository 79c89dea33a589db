"""The RL benchmark: bounded reward, action repeat, scaled observation, constraints, variants, score."""

import hashlib
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from capri_gym import ControllerPolicy
from capri_gym.env import VARIANTS, CapriArmEnv, CapriArmVectorEnv
from capri_gym.env.task import CONSTRAINT_NAMES, SCALED_NAMES, TaskOptions, scale_observation
from capri_gym.env.variants import variant
from capri_gym.metrics import FAIL_ERR2
from capri_gym.rl.score import controller_runs, episode_score, score_runs

RL = {k: v for k, v in VARIANTS["capri_gym/CapriArm-Ideal-v0"].kwargs.items() if k != "episode_length"}
LADDER = [v for v in VARIANTS if VARIANTS[v].reward_threshold is not None]


def _digest(env, actions, seed=3):
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256(obs.tobytes())
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
        h.update(np.array([info[k] for k in ("reward_e11", "reward_e12", "reward_input",
                                             "reward_termination", "e11", "e12", "e12m")]).tobytes())
        if te or tr:
            break
    h.update(np.array([info["metrics"][k] for k in sorted(info["metrics"])], dtype=float).tobytes())
    return h.hexdigest()[:16]


# ---- action_repeat=1 is the env as it was -------------------------------------------------
def test_action_repeat_1_is_the_env_before_the_rl_options_bit_for_bit():
    """Digest of observations, rewards, reward terms and metrics under random actions (some
    beyond the limit), computed with the env of main before the RL options were added."""
    acts = np.random.default_rng(0).uniform(-1.2, 1.2, (300, 2))
    for kw in ({}, {"action_repeat": 1}, {"action_repeat": 1, "cost_cap": None, "obs_scaling": None}):
        assert _digest(CapriArmEnv(episode_length=0.3, artefacts="paper", **kw), acts) == "bcd79b89d8832fd4"


def test_action_repeat_n_is_n_periods_of_the_same_action_with_rewards_summed():
    acts = np.random.default_rng(1).uniform(-0.5, 0.5, (60, 2))
    fast = CapriArmEnv(episode_length=0.3, artefacts="paper", cost_cap=2.0, action_repeat=1)
    slow = CapriArmEnv(episode_length=0.3, artefacts="paper", cost_cap=2.0, action_repeat=5)
    fast.reset(seed=4)
    slow.reset(seed=4)
    for a in acts:
        total = 0.0
        for _ in range(5):
            obs1, r1, te1, tr1, info1 = fast.step(a)
            total += r1
        obs5, r5, te5, tr5, info5 = slow.step(a)
        np.testing.assert_array_equal(obs5, obs1)
        assert r5 == total  # the same periods' rewards, added in the same order
        assert (te5, tr5) == (te1, tr1) and info5["t"] == info1["t"]
        if te5 or tr5:
            break
    assert tr5 and info5["metrics"] == info1["metrics"]  # the paper criterion, unchanged


def test_compiled_capped_reward_equals_the_numpy_form_up_to_divergence():
    """LaneBatch.REW (what the envs pay) equals TaskOptions.period_reward bit for bit, the
    diverging period's penalty included."""
    env = CapriArmEnv(episode_length=2.0, artefacts="paper", cost_cap=2.0)
    task, lanes = env.task, env.lanes
    penalty = task.termination_penalty(env.setup.weights, env.setup.sim.n_steps)
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    capped = 0
    for k in range(2000):
        a = rng.uniform(0.5, 1.0, 2) if k > 200 else rng.uniform(-1, 1, 2)  # then drive it off
        _, r, te, tr, _ = env.step(a)
        expect = task.period_reward(lanes.OUT[:1], lanes.status[:1] != 0, penalty)[0]
        assert r == expect
        capped += lanes.OUT[0, 1] < -2.0 or lanes.OUT[0, 2] < -2.0
        if te or tr:
            break
    assert te and r < -penalty / 2 and capped  # it diverged, and the cap was reached before


def test_the_cap_changes_rewards_only_not_the_traces():
    acts = np.random.default_rng(2).uniform(-1.0, 1.0, (300, 2))
    plain, capped = CapriArmEnv(episode_length=0.3), CapriArmEnv(episode_length=0.3, cost_cap=0.01)
    plain.reset(seed=1)
    capped.reset(seed=1)
    for a in acts:
        o1, r1, *_ = plain.step(a)
        o2, r2, te, tr, info = capped.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r2 >= r1
        if te or tr:
            break
    np.testing.assert_array_equal(plain.lanes.TR, capped.lanes.TR)  # errors and commands


def test_vector_env_with_rl_options_matches_the_single_env_lane_by_lane():
    kw = {**RL, "artefacts": "paper", "episode_length": 0.2}
    venv = CapriArmVectorEnv(3, **kw)
    envs = [CapriArmEnv(**kw) for _ in range(3)]
    obs, _ = venv.reset(seed=[5, 6, 7])
    for i, e in enumerate(envs):
        np.testing.assert_array_equal(e.reset(seed=5 + i)[0], obs[i])
    acts = np.random.default_rng(3).uniform(-1, 1, (40, 3, 2))
    for a in acts:
        obs, r, te, tr, infos = venv.step(a)
        for i, e in enumerate(envs):
            o, ri, tei, tri, info = e.step(a[i])
            np.testing.assert_array_equal(o, obs[i])
            assert ri == r[i]  # the same periods' rewards, summed in the same order
            assert info["cost"] == infos["cost"][i]
        if tr.all():
            break
    assert tr.all()


# ---- ending early is always worse -----------------------------------------------------------
_DIV_KW = {**RL, "episode_length": 0.4, "max_angle": 1.0, "max_speed": 30.0}


def _episode_return(gain: float, bias: tuple[float, float], wobble: float, seed: int) -> tuple[float, bool]:
    env = CapriArmEnv(**_DIV_KW)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total = 0.0
    while True:
        a = -gain * obs[[18, 19]] / 10.0 + np.asarray(bias) + wobble * rng.standard_normal(2)
        obs, r, te, tr, _ = env.step(a)
        total += r
        if te or tr:
            return total, te


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(gain=st.floats(0.0, 20.0), b1=st.floats(-1.0, 1.0), b2=st.floats(-1.0, 1.0),
       wobble=st.floats(0.0, 2.0), seed=st.integers(0, 3))
def test_a_diverging_policy_returns_less_than_any_policy_that_does_not(gain, b1, b2, wobble, seed):
    """Any non-diverging episode costs at most n_periods x max_period_cost; a diverging one
    costs more than that (its penalty alone): so it is below every non-diverging return."""
    env = CapriArmEnv(**_DIV_KW)
    bound = env.task.max_period_cost(env.setup.weights) * env.setup.sim.n_steps
    ret, diverged = _episode_return(gain, (b1, b2), wobble, seed)
    assert math.isfinite(ret)
    assert (ret < -bound) if diverged else (ret >= -bound)


def test_the_property_test_sees_both_outcomes():
    assert _episode_return(0.0, (1.0, 1.0), 0.0, 0)[1]          # full current: diverges
    assert not _episode_return(0.0, (0.0, 0.0), 0.0, 0)[1]      # no current: the arm stays at rest


# ---- observation, constraints ---------------------------------------------------------------
def test_fixed_scaling_is_the_agents_features_and_documented():
    env = CapriArmEnv(obs_scaling="fixed", episode_length=0.1)
    raw = CapriArmEnv(episode_length=0.1)
    o, _ = env.reset(seed=0)
    r, _ = raw.reset(seed=0)
    np.testing.assert_array_equal(o, scale_observation(r[None])[0])
    assert env.observation_space.shape == (len(SCALED_NAMES),) and env.observation_space.contains(o)


def test_constraint_costs_compiled_and_numpy_forms_agree():
    """The env's compiled monitor (every step's info) equals ConstraintLimits.costs bit for bit."""
    env = CapriArmEnv(episode_length=0.5)
    lim = env.setup.task.limits
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    seen = []
    for _ in range(500):
        u = rng.uniform(-2, 2, 2)
        _, _, te, tr, info = env.step(u)
        expect = lim.costs(u[None], env.state[None])[0]
        np.testing.assert_array_equal([info[n] for n in CONSTRAINT_NAMES], expect)
        assert info["cost"] == expect.sum()
        seen.append(expect)
        if te or tr:
            break
    seen = np.array(seen)
    assert (seen >= 0).all() and (seen > 0).any() and (seen == 0).any()
    u, x = rng.uniform(-2, 2, (50, 2)), rng.uniform(-10, 10, (50, 6)) * [1, 0.05, 0.05, 1, 1, 1]
    batched = lim.costs(u, x)
    assert (batched >= 0).all() and (batched[:, 2] > 0).any() and (batched[:, 1] == 0).any()


def test_task_options_reject_bad_values_with_a_named_error():
    for kw, word in (({"cost_cap": -1.0}, "cost_cap"), ({"action_repeat": 0}, "action_repeat"),
                     ({"obs_scaling": "running"}, "obs_scaling")):
        with pytest.raises(ValueError, match=word):
            TaskOptions(**kw)


# ---- the registered ladder ------------------------------------------------------------------
@pytest.mark.parametrize("env_id", list(VARIANTS))
def test_every_variant_passes_both_checkers(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check_env

    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, episode_length=0.2)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    spec = gym.spec(env_id)
    assert spec.max_episode_steps == VARIANTS[env_id].max_episode_steps
    assert (spec.reward_threshold is None) == (VARIANTS[env_id].reward_threshold is None)


def test_every_variant_is_made_by_id_in_a_fresh_interpreter_without_importing_the_package():
    """Gymnasium >= 1.0 reads no plugin entry points; its ``module:id`` form imports the module."""
    ids = ",".join(repr(f"capri_gym:{v}") for v in VARIANTS)
    code = ("import gymnasium as gym\n"
            f"for i in [{ids}]:\n"
            "    env = gym.make(i)\n"
            "    env.reset(seed=0)\n"
            "    assert env.spec.max_episode_steps > 0, i\n"
            "print('ok')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "ok"


@pytest.mark.parametrize("env_id", LADDER)
def test_reward_threshold_is_pd_with_the_paper_gains_on_the_variant(env_id):
    env = gym.make(env_id)
    policy = ControllerPolicy("pd", "paper", env=env)
    obs, _ = env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        obs, r, te, tr, info = env.step(policy.predict(obs)[0])
        total, steps = total + r, steps + 1
        if te or tr:
            break
    assert tr and not te and steps == env.spec.max_episode_steps
    assert "metrics" in info  # the TimeLimit truncation and the env's own fall on the same step
    assert total == pytest.approx(VARIANTS[env_id].reward_threshold, rel=1e-9)


def test_metrics_after_a_shorter_time_limit_are_one_call_away():
    env = gym.make("capri_gym/CapriArm-v0", episode_length=1.0, max_episode_steps=150)
    env.reset(seed=0)
    for _ in range(150):
        _, _, te, tr, info = env.step(np.zeros(2))
    assert tr and not te and "metrics" not in info  # TimeLimit cut the env's episode short
    m = env.unwrapped.episode_metrics()
    assert m["t_end"] == pytest.approx(0.15) and math.isfinite(m["err2"]) and not m["failed"]


def test_unknown_variant_names_the_allowed_ones():
    with pytest.raises(ValueError, match="CapriArm-Ideal-v0"):
        variant("CapriArm-Hard-v9")


# ---- the score ------------------------------------------------------------------------------
def test_a_failed_episode_gets_a_finite_score_worse_than_any_completed_one():
    failed_early = {"failed": True, "diverged": True, "t_end": 1.5, "err2": math.nan}
    failed_late = {"failed": True, "diverged": True, "t_end": 15.0, "err2": math.nan}
    useless = {"failed": True, "diverged": False, "t_end": 20.0, "err2": 3e4}
    completed = {"failed": False, "diverged": False, "t_end": 20.0, "err2": 9999.0}
    scores = [episode_score(r, 20.0) for r in (failed_early, failed_late, useless, completed)]
    assert all(math.isfinite(s) for s in scores)
    assert scores[0] > scores[1] > scores[2] >= FAIL_ERR2 > scores[3]
    runs = [{**failed_early, "traj": 1, "perturbation": "exact", "violation_frac": 0.5}] * 3
    agg = score_runs(runs)
    assert math.isfinite(agg["score"]) and agg["failed"] == 3 and agg["t_fail_mean"] == 1.5


def test_a_diverging_controller_is_scored_finitely():
    runs = controller_runs("c2", "paper", 1, [0], "ideal", T=2.0)  # C2 diverges at 1 ms (capri-model.md)
    assert runs[0]["failed"]
    agg = score_runs([{**r, "traj": 1, "perturbation": "exact"} for r in runs], T=2.0)
    assert math.isfinite(agg["score"]) and agg["score"] > FAIL_ERR2


def test_controller_runs_from_the_batch_equal_the_env_runs():
    from capri_gym.rl.evaluate import controller_act, episode_metrics

    batch = controller_runs("sli", "paper", 1, [0, 1], "paper", T=1.0)
    env = episode_metrics(controller_act("sli", "paper"), 1, [0, 1], {"artefacts": "paper"}, 1.0)
    for b, e in zip(batch, env):
        for key in ("err1", "err2", "ic_peak2", "violation_frac", "failed"):
            assert b[key] == e[key], key


def test_random_variant_draws_reference_plant_and_start_per_reset_reproducibly():
    env = gym.make("capri_gym/CapriArm-Random-v0", episode_length=0.2)
    draws = []
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        base = env.unwrapped
        draws.append((base.lanes.ref.copy(), base.lanes.P[0].copy(), base.lanes.X[0].copy()))
    for a, b in zip(draws[0], draws[2]):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(draws[0], draws[1]):
        assert not np.array_equal(a, b)
    assert base.trajectory.name.startswith("sines")


def test_learning_curve_labels_the_agent_step_with_its_duration(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from capri_gym.rl.plots import learning_curve

    labels = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: labels.append(fig.axes[1].get_xlabel()))
    episodes = [{"timesteps": 10, "return": -5.0}, {"timesteps": 20, "return": -2.0}]
    evals = [{"timesteps": 20, "err1": 1.0, "err2": 2.0}]
    learning_curve(episodes, evals, tmp_path / "c.png", step_ms=5.0)
    assert labels == ["agent steps (5 ms each)"]
