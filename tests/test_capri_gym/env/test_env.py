"""The Gymnasium env: API contract, determinism, vector lanes, fuzzing, and equality with the core."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import capri_gym
from capri_gym import ControllerPolicy, rollout, rollout_batch
from capri_gym.env import ENV_ID, NOBS, OBS_NAMES, CapriArmEnv, CapriArmVectorEnv
from capri_gym.env.layout import OBS_PREV, OBS_REF, OBS_Y

SHORT = 0.3  # s


def _run(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


def _assert_same(run_a, run_b):
    assert len(run_a) == len(run_b)
    for a, b in zip(run_a, run_b):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        assert a[4].keys() == b[4].keys()
        for key in a[4]:
            assert a[4][key] == b[4][key] or (a[4][key] != a[4][key] and b[4][key] != b[4][key]), key


# ---- Gymnasium contract ------------------------------------------------------------------------
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("artefacts", ["paper", "ideal", "realistic"])
def test_check_env_passes_without_warnings(render_mode, artefacts):
    env = gym.make(ENV_ID, episode_length=SHORT, artefacts=artefacts, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_registered_on_import_with_its_spaces():
    assert ENV_ID in gym.registry and capri_gym.ControllerPolicy is ControllerPolicy
    env = gym.make(ENV_ID, trajectory=3, artefacts="ideal", episode_length=1.0)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.shape == (NOBS,) and env.observation_space.dtype == np.float32
    assert env.unwrapped.setup.artefacts.name == "ideal"
    assert gym.make(ENV_ID).unwrapped.setup.artefacts.name == "paper"  # the default profile


def test_docstring_observation_table_is_the_layout():
    doc = CapriArmEnv.__doc__
    rows = [line.split("|")[2].strip() for line in doc.splitlines()
            if line.strip().startswith("| ") and line.split("|")[1].strip()[:1].isdigit()
            and "Ic" not in line]
    names = []
    for cell in rows:
        names += [n.strip() for n in cell.split(",")]
    listed = [n for n in names if n != "..."]
    for name in listed:
        assert name in OBS_NAMES
    assert [n for n in OBS_NAMES if n in listed] == listed
    assert {"p11m", "v22m", "p11d", "p12d''''", "u1_prev", "u2_prev"} <= set(listed)
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                    "## Starting State", "## Episode End", "## Arguments", "## Version History"):
        assert section in doc


def test_observation_holds_the_exact_measurement_reference_and_previous_action():
    env = CapriArmEnv(trajectory=1, episode_length=SHORT)
    env.reset(seed=2)
    for _ in range(50):
        obs, *_ = env.step(np.array([0.3, -1.7]))
    np.testing.assert_array_equal(obs[OBS_Y:OBS_Y + 6], env.measurement.astype(np.float32))
    np.testing.assert_array_equal(obs[OBS_REF:OBS_REF + 10], env.reference.reshape(-1).astype(np.float32))
    np.testing.assert_array_equal(obs[OBS_PREV:], np.float32([0.3, -1.0]))
    assert env.time == pytest.approx(0.05)


# ---- rewards, episode end, options -------------------------------------------------------------
def test_reward_is_the_sum_of_its_terms_and_the_tracking_terms_sum_to_the_paper_criterion():
    env = CapriArmEnv(trajectory=1, artefacts="paper", episode_length=1.0)
    obs, _ = env.reset(seed=0)
    policy = ControllerPolicy("pd", "paper", env=env)
    terms = {"reward_e11": 0.0, "reward_e12": 0.0}
    done = False
    while not done:
        obs, reward, term, trunc, info = env.step(policy.predict(obs)[0])
        parts = [info[k] for k in ("reward_e11", "reward_e12", "reward_input", "reward_termination")]
        assert reward == pytest.approx(sum(parts), rel=1e-12, abs=1e-15)
        if info["t"] > 0.5:
            for k in terms:
                terms[k] += info[k]
        done = term or trunc
    assert trunc and not term and info["reason"] == ""
    m = info["metrics"]  # window (0.5, 1.0) s for a 1 s episode
    assert -terms["reward_e11"] == pytest.approx(m["err1"], rel=2e-3)
    assert -terms["reward_e12"] == pytest.approx(m["err2"], rel=2e-3)


def test_divergence_terminates_with_its_reason_and_the_termination_penalty():
    env = CapriArmEnv(artefacts="ideal", episode_length=5.0, reward_weights={"termination": 500.0})
    env.reset(seed=0)
    for _ in range(5000):
        obs, reward, term, trunc, info = env.step(np.array([1.0, -1.0]))
        if term or trunc:
            break
    assert term and not trunc and info["reason"] == "angle bound exceeded"
    assert info["reward_termination"] == -500.0 and info["metrics"]["diverged"]
    assert env.observation_space.contains(obs)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2))


def test_reset_options_select_trajectory_and_initial_state():
    env = CapriArmEnv(trajectory=1, artefacts="ideal", episode_length=SHORT)
    x0 = [0.1, 0.4, 0.4, 0.0, 0.0, 0.0]
    obs, info = env.reset(seed=1, options={"trajectory": 3, "x0": x0})
    np.testing.assert_array_equal(obs[:6], np.float32(x0))
    assert info == {"run_seed": 1, "t": 0.0}
    env.step(np.zeros(2))
    np.testing.assert_array_equal(env.reference, capri_gym.trajectories.make_reference(3)(1e-3)[:, :5])
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"traj": 2})
    with pytest.raises(ValueError, match="x0 must be 6 finite values"):
        env.reset(options={"x0": [0.0, np.nan, 0, 0, 0, 0]})


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="unknown artefact profile"):
        CapriArmEnv(artefacts="nope")
    with pytest.raises(ValueError, match="reward weight"):
        CapriArmEnv(reward_weights={"input": -1.0})
    with pytest.raises(ValueError, match="unknown reward weight"):
        CapriArmEnv(reward_weights={"e13": 1.0})
    with pytest.raises(ValueError, match="render_mode"):
        CapriArmEnv(render_mode="ascii")
    env = CapriArmEnv(episode_length=SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env.step(np.zeros(3))


# ---- determinism -----------------------------------------------------------------------------------
def test_same_seed_same_episode_other_seed_other_noise():
    actions = np.random.default_rng(0).uniform(-1, 1, (400, 2))
    env = CapriArmEnv(artefacts="realistic", episode_length=SHORT)
    first = _run(env, actions, seed=5)
    _assert_same(first, _run(env, actions, seed=5))
    _assert_same(first, _run(CapriArmEnv(artefacts="realistic", episode_length=SHORT), actions, seed=5))
    other = _run(env, actions, seed=6)
    assert not np.array_equal(first[10][0], other[10][0])
    # reset() without a seed continues deterministically from the last seeded reset
    env.reset(seed=9)
    seeds_a = [env.reset()[1]["run_seed"] for _ in range(3)]
    env.reset(seed=9)
    assert [env.reset()[1]["run_seed"] for _ in range(3)] == seeds_a


def test_make_vec_lanes_equal_single_envs_with_the_corresponding_seeds():
    n, T = 3, 0.2
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", episode_length=T,
                        artefacts="realistic")
    assert isinstance(venv.unwrapped, CapriArmVectorEnv)
    envs = [CapriArmEnv(episode_length=T, artefacts="realistic") for _ in range(n)]
    obs, infos = venv.reset(seed=10)
    np.testing.assert_array_equal(obs, np.array([e.reset(seed=10 + i)[0] for i, e in enumerate(envs)]))
    np.testing.assert_array_equal(infos["run_seed"], [10, 11, 12])
    rng = np.random.default_rng(0)
    done, ended = np.zeros(n, bool), 0
    for _ in range(int(2.5 * T / 1e-3)):  # two episodes and a half, with autoresets
        a = rng.uniform(-1.2, 1.2, (n, 2))
        o, r, te, tr, info = venv.step(a)
        for i, e in enumerate(envs):
            if done[i]:
                so, _ = e.reset()
                sr, ste, stt = 0.0, False, False
            else:
                so, sr, ste, stt, sinfo = e.step(a[i])
                assert info["reward_e12"][i] == sinfo["reward_e12"]
                if ste or stt:
                    assert info["_metrics"][i]
                    assert info["metrics"]["err2"][i] == sinfo["metrics"]["err2"]
                    ended += 1
            np.testing.assert_array_equal(o[i], so)
            assert (r[i], te[i], tr[i]) == (sr, ste, stt)
        done = te | tr
    assert ended == 2 * n


# ---- fuzzing ----------------------------------------------------------------------------------------
_ENVS = {}


def _fuzz_env(saturation):
    key = saturation
    if key not in _ENVS:
        over = None if saturation else {"saturation": None}
        _ENVS[key] = CapriArmEnv(artefacts="paper", artefact_overrides=over, episode_length=0.05)
    return _ENVS[key]


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
extreme = st.sampled_from([1e300, -1e300, 1e30, -3.4e38, 5e-324, 0.0, 1.0, -1.0])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions=st.lists(st.tuples(st.one_of(finite, extreme), st.one_of(finite, extreme)),
                        min_size=1, max_size=60),
       saturation=st.booleans(), seed=st.integers(0, 2**32))
def test_random_and_extreme_actions_give_finite_observations_in_the_space(actions, saturation, seed):
    env = _fuzz_env(saturation)
    obs, _ = env.reset(seed=seed)
    for a in actions:
        obs, reward, term, trunc, info = env.step(np.array(a))
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert np.isfinite(reward)
        if term or trunc:
            break


@settings(max_examples=30, deadline=None)
@given(bad=st.sampled_from([np.nan, np.inf, -np.inf]), index=st.integers(0, 1), steps=st.integers(0, 5))
def test_non_finite_actions_raise_a_clear_error_and_change_nothing(bad, index, steps):
    env = _fuzz_env(True)
    env.reset(seed=0)
    for _ in range(steps):
        env.step(np.zeros(2))
    before = env.state, env.time
    a = np.zeros(2)
    a[index] = bad
    with pytest.raises(ValueError, match="actions must be finite"):
        env.step(a)
    np.testing.assert_array_equal(env.state, before[0])
    assert env.time == before[1]
    env.step(np.zeros(2))  # the env is still usable


def test_vector_env_rejects_non_finite_actions():
    venv = CapriArmVectorEnv(2, episode_length=SHORT)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be finite"):
        venv.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))


# ---- a paper controller through the env equals the core ----------------------------------------------
@pytest.mark.parametrize("name, traj, profile, seed", [
    ("c4", 1, "paper", 0), ("pd", 1, "paper", 3), ("spb", 3, "realistic", 1),
    ("c1", 1, "paper", 2),  # diverges: the same failure at the same time
    ("sli", 2, "all_nosat_mm_fr", 4),
])
def test_controller_policy_in_the_env_is_bit_identical_to_rollout(name, traj, profile, seed):
    env = gym.make(ENV_ID, trajectory=traj, artefacts=profile)
    policy = ControllerPolicy(name, "paper", env=env)
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        done = term or trunc
    ref = rollout(name, traj=traj, gains="paper", seed=seed, artefacts=profile)
    m = info["metrics"]
    assert (m["err1"], m["err2"], m["err2_meas"]) == (ref.metrics["err1"], ref.metrics["err2"],
                                                      ref.metrics["err2_meas"]) or ref.diverged
    lanes = env.unwrapped.lanes
    np.testing.assert_array_equal(lanes.err[0][:, :2], ref.e)
    np.testing.assert_array_equal(lanes.cmd[0], ref.ic)
    assert term == ref.diverged and info["t_end"] == pytest.approx(ref.t_diverged or 20.0)
    for key, value in ref.metrics.items():
        assert m[key] == value or (m[key] != m[key] and value != value), key


def test_controller_policy_in_the_vector_env_equals_the_batched_lanes():
    seeds = np.arange(4)
    venv = CapriArmVectorEnv(len(seeds), trajectory=1, artefacts="realistic", episode_length=3.0)
    policy = ControllerPolicy("c3", "paper", env=venv)
    obs, _ = venv.reset(seed=0)
    for _ in range(3000):
        obs, _, term, trunc, info = venv.step(policy.predict(obs)[0])
    assert trunc.all()
    for core in ("scalar", "exact"):  # the scalar core and the lane-vector core
        batch = rollout_batch("c3", "paper", 1, seeds, T=3.0, artefacts="realistic", core=core)
        np.testing.assert_array_equal(venv.lanes.err[:, :, :2], batch.result.err[:, :, :2])
        np.testing.assert_array_equal(venv.lanes.cmd, batch.result.cmd)
        np.testing.assert_array_equal(info["metrics"]["err2"], batch.metrics["err2"])


def test_unbound_policy_from_float32_observations_is_close_to_the_bound_one():
    env = CapriArmEnv(trajectory=1, artefacts="paper", episode_length=2.0)
    results = []
    for bound in (True, False):
        policy = ControllerPolicy("c4", "paper", env=env if bound else None)
        obs, _ = env.reset(seed=0)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
            done = term or trunc
        results.append(info["metrics"]["err2"])
    assert results[1] == pytest.approx(results[0], rel=0.05)
    batch, _ = ControllerPolicy("pd").predict(np.zeros((3, NOBS), np.float32))
    assert batch.shape == (3, 2)


# ---- section 7 through the env (case (c), trajectory 1, seeds 0-7) -----------------------------------
#            err1 mean, err2 mean, failures of 8 (capri-artefacts.md 7.1)
TABLE_71_C = {"pd": (1.67, 226.0, 0), "sli": (0.442, 34.8, 0), "spb": (1.28, 22.7, 0),
              "c4": (2.22, 9.30, 0), "c1": (None, None, 8)}


@pytest.mark.parametrize("name", sorted(TABLE_71_C))
def test_section_7_1_case_c_rows_reproduce_through_the_vector_env(name):
    err1, err2, failures = TABLE_71_C[name]
    venv = gym.make_vec(ENV_ID, num_envs=8, vectorization_mode="vector_entry_point", trajectory=1,
                        artefacts="paper")
    policy = ControllerPolicy(name, "paper", env=venv)
    obs, _ = venv.reset(seed=0)
    metrics = [None] * 8
    while any(m is None for m in metrics):
        obs, _, term, trunc, info = venv.step(policy.predict(obs)[0])
        for i in np.flatnonzero(info.get("_metrics", np.zeros(8, bool))):
            if metrics[i] is None:
                metrics[i] = {k: info["metrics"][k][i] for k in ("err1", "err2", "failed")}
    failed = np.array([m["failed"] for m in metrics])
    assert failed.sum() == failures
    if failures < 8:
        assert np.mean([m["err1"] for m in metrics]) == pytest.approx(err1, rel=0.01)
        assert np.mean([m["err2"] for m in metrics]) == pytest.approx(err2, rel=0.01)


# ---- rendering -----------------------------------------------------------------------------------
def test_rgb_array_frames_show_the_arm_moving():
    env = CapriArmEnv(render_mode="rgb_array", artefacts="ideal", episode_length=SHORT,
                      x0=[0.5, 1.0, 0.9, 0, 0, 0])
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (400, 400, 3) and first.dtype == np.uint8
    for _ in range(100):
        env.step(np.array([1.0, 1.0]))
    assert not np.array_equal(first, env.render())
    assert env.metadata["render_fps"] == 50 and env.steps_per_frame == 20


def test_human_mode_runs_headless(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = CapriArmEnv(render_mode="human", render_fps=1000, episode_length=0.01)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(10):
            env.step(np.zeros(2))
    env.close()


def test_step_benchmark_reports_capri_against_cartpole():
    from capri_gym.bench.env_step import env_step_benchmark, format_benchmark

    result = env_step_benchmark(steps=300, lanes=4)
    for key in ("capri_make_us", "capri_unwrapped_us", "cartpole_make_us", "cartpole_unwrapped_us",
                "capri_vector_per_lane_us"):
        assert 0 < result[key] < 1e5
    assert "CartPole-v1" in format_benchmark(result)


def test_human_mode_without_a_display_says_so(caplog, monkeypatch):
    """Issue 13 item 16: render_mode='human' on a file-only backend says so (once) instead of
    showing nothing."""
    import matplotlib

    from capri_gym.env import render

    matplotlib.use("Agg")
    monkeypatch.setattr(render, "_SAID_NO_WINDOW", False)
    env = CapriArmEnv(render_mode="human", render_fps=1000, episode_length=0.01)
    with caplog.at_level("WARNING", logger="capri_gym.env"):
        env.reset(seed=0)
        env.close()
        env.reset(seed=1)
    said = [r.getMessage() for r in caplog.records if "opens no window" in r.getMessage()]
    assert len(said) == 1 and "render_mode='human' opens no window: matplotlib's backend is" in said[0]
    env.close()
