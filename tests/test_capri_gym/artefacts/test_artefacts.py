"""The artefact stages (capri-artefacts.md sections 2-4, 6): statistics, order, streams, profiles."""

import argparse
import math

import numpy as np
import pytest

from capri_gym import rollout_batch
from capri_gym.artefacts import (
    actuate_sequence,
    add_artefact_arguments,
    artefacts_from_args,
    get_profile,
    measure_sequence,
    noise_blocks,
    parse_overrides,
    profile_names,
    streams,
)
from capri_gym.artefacts.config import STREAM_MISMATCH
from capri_gym.artefacts.stages import A_DELAY, NS, _reset_state
from capri_gym.controllers import get_controller
from capri_gym.model import accelerations, plant_array
from capri_gym.model.dynamics import _rhs
from capri_gym.sim import SimConfig, open_loop, run_batch
from capri_gym.sim.kernels import advance as _advance
from capri_gym.trajectories import make_reference

N, NKT = 25.0, 3.125
ENC_STEP = 2 * math.pi / (4 * 500 * N)
POT_G = 20.0 / math.radians(340.0)
POT_STEP = 20.0 / 2**16 / POT_G  # rad
TACH_G = 6e-3 / (2 * math.pi / 60) * N  # V per link rad/s
TACH_STEP = 20.0 / 2**16 / TACH_G  # rad/s
DAC_STEP = 2 * 2.4 / 2**12  # A


def _states(n, **columns):
    X = np.zeros((n, 6))
    for name, value in columns.items():
        X[:, ("p11", "p12", "p22", "v11", "v12", "v22").index(name)] = value
    return X


# ---- each stage against its definition ---------------------------------------------------------
def test_encoders_quantise_p11_and_p22_to_the_count_without_bias():
    assert get_profile("enc").encoders.step(N) == pytest.approx(1.2566e-4, rel=1e-4)
    p = np.linspace(-3.0, 3.0, 20001)
    y = measure_sequence(get_profile("enc"), _states(p.size, p11=p, p22=-p, p12=p, v11=1.0))
    for col, sign in ((0, 1), (2, -1)):
        counts = y[:, col] / ENC_STEP
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        err = y[:, col] - sign * p
        assert np.max(np.abs(err)) <= ENC_STEP / 2 * (1 + 1e-9)
        assert abs(err.mean()) < 0.02 * ENC_STEP
        assert err.std() == pytest.approx(ENC_STEP / math.sqrt(12), rel=0.03)
    np.testing.assert_array_equal(y[:, [1, 3]], _states(p.size, p12=p, v11=1.0)[:, [1, 3]])


def test_potentiometer_adc_step_range_and_relative_mounting():
    cfg = get_profile("pot", {"potentiometer.sigma": 0.0})
    phi = np.linspace(-3.2, 3.2, 40001)
    p11 = 0.3
    y = measure_sequence(cfg, _states(phi.size, p11=p11, p12=p11 + phi))
    phim = y[:, 1] - p11  # encoders off: p11m = p11
    assert POT_STEP == pytest.approx(9.05e-5, rel=2e-3)
    levels = phim / POT_STEP
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-6)
    inside = np.abs(phi) < 2.96
    assert np.max(np.abs(phim - phi)[inside]) <= POT_STEP / 2 * (1 + 1e-9)
    assert phim.max() == pytest.approx((2**15 - 1) * POT_STEP)
    assert phim.min() == pytest.approx(-(2**15) * POT_STEP)
    assert phim.max() == pytest.approx(2.967, abs=1e-3)
    cfg_abs = get_profile("pot", {"potentiometer.sigma": 0.0, "potentiometer.mounting": "absolute"})
    absolute = measure_sequence(cfg_abs, _states(5, p11=p11, p12=1.0))
    assert absolute[0, 1] == pytest.approx(1.0, abs=POT_STEP)


def test_potentiometer_noise_rms():
    n = 200_000
    y = measure_sequence(get_profile("pot"), _states(n, p11=0.1, p12=0.5), seed=4)
    e = y[:, 1] - 0.5
    expected = math.sqrt(1.5e-3**2 + POT_STEP**2 / 12)
    assert e.std() == pytest.approx(expected, rel=0.01)
    assert abs(e.mean()) < 3 * expected / math.sqrt(n) + POT_STEP / 2
    np.testing.assert_array_equal(y[:, 4], 0.0)  # pot alone: exact p12'


@pytest.mark.parametrize("cutoff, rms", [(50.0, 0.435), (math.inf, 2.12)])
def test_velocity_estimate_noise_rms_from_the_potentiometer(cutoff, rms):
    cfg = get_profile("potvel", {"velocity.cutoff_hz": cutoff})
    alpha = cfg.velocity.alpha(1e-3)
    formula = 1.5e-3 * alpha / 1e-3 * math.sqrt(2 / (2 - alpha))
    assert formula == pytest.approx(rms, rel=3e-3)
    v = measure_sequence(cfg, _states(200_000, p12=0.2), seed=1)[1000:, 4]
    assert v.std() == pytest.approx(formula, rel=0.015)


def test_velocity_estimator_filter_of_the_exact_p12():
    cfg = get_profile("vel")
    alpha = 1 - math.exp(-2 * math.pi * 50 * 1e-3)
    assert cfg.velocity.alpha(1e-3) == pytest.approx(0.26960, abs=1e-5)
    t = np.arange(200) * 1e-3
    y = measure_sequence(cfg, _states(t.size, p12=2.0 * t, v12=2.0))  # ramp at 2 rad/s
    expected = np.zeros(t.size)
    for k in range(1, t.size):  # d_0 = 0, then the exact difference 2 rad/s
        expected[k] = expected[k - 1] + alpha * (2.0 - expected[k - 1])
    np.testing.assert_allclose(y[:, 4], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(y[:, 1], 2.0 * t)


def test_tachometer_gain_quantisation_ripple_and_noise():
    cfg = get_profile("tach")
    assert cfg.tachometers.gain(N) == pytest.approx(1.4324, abs=1e-4)
    assert TACH_STEP == pytest.approx(2.1e-4, rel=0.03)
    exact = measure_sequence(get_profile("tach_sat"), _states(1, v11=3.0, v22=-2.0))
    for col, v in ((3, 3.0), (5, -2.0)):
        assert exact[0, col] / TACH_STEP == pytest.approx(round(exact[0, col] / TACH_STEP), abs=1e-6)
        assert abs(exact[0, col] - v) <= TACH_STEP / 2
    n, v = 200_000, 3.0
    y = measure_sequence(cfg, _states(n, v11=v, v22=v), seed=2)
    rms = math.sqrt((TACH_G * v * 0.005) ** 2 + 5e-3**2) / TACH_G
    for col in (3, 5):
        assert y[:, col].mean() == pytest.approx(v, abs=4 * rms / math.sqrt(n) + TACH_STEP)
        assert y[:, col].std() == pytest.approx(math.sqrt(rms**2 + TACH_STEP**2 / 12), rel=0.01)
    assert np.corrcoef(y[:, 3], y[:, 5])[0, 1] == pytest.approx(0.0, abs=0.01)


def test_tachometer_clipping_speed_and_no_clip_variant():
    cfg = get_profile("tach_sat")
    assert cfg.tachometers.clipping_speed(N) == pytest.approx(6.981, abs=1e-3)
    speeds = np.linspace(-9.0, 9.0, 1001)
    X = _states(speeds.size, v11=speeds, v22=speeds)
    y = measure_sequence(cfg, X)
    top = (2**15 - 1) * TACH_STEP
    assert y[:, 3].max() == pytest.approx(top) and y[:, 3].min() == pytest.approx(-(2**15) * TACH_STEP)
    assert top == pytest.approx(6.981, abs=1e-3)
    free = measure_sequence(get_profile("tach_sat", {"tachometers.clip": False}), X)
    np.testing.assert_allclose(free[:, 3], speeds, atol=TACH_STEP / 2 + 1e-12)


def _burst_blocks(blocks, sat_len, quiet=25):
    one = np.zeros(sat_len + quiet)
    one[:sat_len] = 8.0  # above the clipping speed
    v = np.tile(one, blocks)
    return _states(v.size, v11=v, v22=v), sat_len + quiet


def test_burst_after_saturation_decays_with_tau_and_stops_after_the_window():
    blocks, sat_len = 4000, 5
    X, period = _burst_blocks(blocks, sat_len)
    y = measure_sequence(get_profile("tach_sat"), X, seed=7)[:, 3].reshape(blocks, period)
    after = y[:, sat_len:]  # n = 0, 1, ... samples since the exit
    burst = 1.0 / TACH_G  # 1 V RMS (0.70 rad/s)
    assert burst == pytest.approx(0.70, abs=0.005)
    for n in range(10):
        expected = burst * math.exp(-n * 1e-3 / 2e-3)
        assert after[:, n].std() == pytest.approx(expected, rel=0.06), n
    np.testing.assert_array_equal(after[:, 10:], 0.0)  # window of 10 samples, exact speed 0


def test_no_burst_after_a_single_saturated_sample():
    X, period = _burst_blocks(200, sat_len=1)
    y = measure_sequence(get_profile("tach_sat"), X, seed=7)[:, 3].reshape(200, period)
    np.testing.assert_array_equal(y[:, 1:], 0.0)
    X2, period2 = _burst_blocks(200, sat_len=2)
    y2 = measure_sequence(get_profile("tach_sat"), X2, seed=7)[:, 3].reshape(200, period2)
    assert np.all(y2[:, 2] != 0.0)


def test_dac_step_and_the_current_limit():
    u = np.linspace(-1.5, 1.5, 30001)
    U = np.stack([u, -u], axis=1)
    tau = actuate_sequence(get_profile("dac"), U)
    assert DAC_STEP * 1e3 == pytest.approx(1.17, abs=0.005)
    levels = tau / NKT / DAC_STEP
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-6)
    assert tau.max() == pytest.approx(2047 * DAC_STEP * NKT)
    assert tau.min() == pytest.approx(-2048 * DAC_STEP * NKT)
    inside = np.abs(u) < 0.99
    assert np.max(np.abs(tau[inside, 0] - u[inside] * 2.4 * NKT)) <= DAC_STEP / 2 * NKT * (1 + 1e-9)
    ideal = actuate_sequence(get_profile("ideal"), U)
    np.testing.assert_allclose(ideal[:, 0], np.clip(u, -1, 1) * 7.5, rtol=1e-15, atol=1e-15)
    wide = actuate_sequence(get_profile("dac", {"dac.full_scale_a": 9.6}), U)
    assert np.min(np.diff(np.unique(wide[:, 0]))) == pytest.approx(4 * DAC_STEP * NKT)


@pytest.mark.parametrize("profile, n_delay", [("delay05", 5), ("delay1", 10)])
def test_computation_delay_uses_the_previous_command_for_the_first_substeps(plant, profile, n_delay):
    A = get_profile(profile).to_array(plant, substeps=10)
    assert A[A_DELAY] == n_delay
    P, S = plant_array(plant), np.zeros(NS)
    _reset_state(S)
    actions = np.random.default_rng(3).uniform(-1, 1, (60, 2))
    x, states = (0.0,) * 6, [np.zeros(6)]
    for u in actions:
        x, _, _ = _advance(P, A, S, x, u[0], u[1], 10, 1e-3)
        states.append(np.array(x))
    tau = actions * 7.5
    prev = np.vstack([np.zeros((1, 2)), tau[:-1]])  # the command of period -1 is 0
    early = (np.arange(10) < n_delay)[None, :, None]  # substep j uses the previous command
    sub = np.where(early, prev[:, None, :], tau[:, None, :])
    ref = open_loop(plant, np.zeros(6), sub.reshape(-1, 2), Ts=1e-3 / 10, substeps=1)[::10]
    np.testing.assert_allclose(np.array(states), ref, rtol=0, atol=1e-13)


def test_friction_acts_inside_the_ode_on_both_motor_chains(plant):
    cfg = get_profile("friction")
    P = cfg.true_plant_array(plant, 0)
    x = np.array([0.1, 0.3, 0.25, 2.0, -1.0, -3.0])
    f = lambda v: 6.25e-3 * v + 0.25 * math.tanh(v / 0.01)  # noqa: E731
    tau = np.array([1.0, -0.5])
    with_fr = np.array(_rhs(P, *x, *tau))[3:]
    expected = accelerations(plant, x, tau - np.array([f(x[3]), f(x[5])]))
    np.testing.assert_allclose(with_fr, expected, rtol=1e-13)
    np.testing.assert_array_equal(get_profile("paper").true_plant_array(plant, 0), plant_array(plant))


def test_mismatch_draws_four_uniforms_from_its_stream_at_reset(plant):
    cfg = get_profile("mismatch")
    for seed in (0, 5):
        u = streams(seed)[STREAM_MISMATCH].uniform(-1, 1, 4)
        p = cfg.true_plant(plant, seed)
        f = 1 + 0.1 * u
        assert (p.J22, p.k, p.m2, p.I2) == pytest.approx((plant.J22 * f[0], plant.k * f[1], plant.m2 * f[2],
                                                          plant.I2 * f[3]), rel=1e-15)
        assert p.h == pytest.approx(plant.h * f[2]) and p.J11 == plant.J11 and p.a2 == plant.a2
    assert cfg.true_plant(plant, 0) != cfg.true_plant(plant, 1)
    fixed = get_profile("mismatch", {"mismatch.factors": [1.1, 0.9, 1.0, 1.0]})
    assert fixed.true_plant(plant, 3).k == pytest.approx(0.9 * plant.k)


# ---- randomness (section 4) ----------------------------------------------------------------------
def test_streams_are_the_spawned_children_of_the_run_seed():
    for seed in (0, 12):
        kids = np.random.SeedSequence(seed).spawn(3)
        for g, kid in zip(streams(seed), kids):
            child = np.random.Generator(np.random.PCG64(kid))
            assert g.standard_normal(5).tolist() == child.standard_normal(5).tolist()


def test_noise_in_chunks_equals_per_period_draws():
    gp, gt, _ = streams(9)
    whole = noise_blocks((True, True), gp, gt, 100)
    gp2, gt2, _ = streams(9)
    parts = np.vstack([noise_blocks((True, True), gp2, gt2, 1) for _ in range(30)]
                      + [noise_blocks((True, True), gp2, gt2, 70)])
    np.testing.assert_array_equal(whole, parts)
    gp3, gt3, _ = streams(9)
    only_tach = noise_blocks((False, True), gp3, gt3, 100)
    np.testing.assert_array_equal(only_tach[:, 0], 0.0)
    np.testing.assert_array_equal(only_tach[:, 1:], whole[:, 1:])


def test_changing_one_stage_level_leaves_the_other_stages_noise_unchanged():
    X = _states(3000, p12=0.4, v11=3.0, v22=7.5 * np.sin(np.arange(3000) * 0.01))
    base = measure_sequence(get_profile("paper"), X, seed=3)
    quiet_pot = measure_sequence(get_profile("paper", {"potentiometer.sigma": 0.0}), X, seed=3)
    no_pot = measure_sequence(get_profile("paper", {"potentiometer": None, "velocity": None}), X, seed=3)
    for other in (quiet_pot, no_pot):
        np.testing.assert_array_equal(other[:, [0, 2, 3, 5]], base[:, [0, 2, 3, 5]])
    quiet_tach = get_profile("paper", {"tachometers.ripple": 0.0, "tachometers.burst_v": 0.0})
    no_ripple = measure_sequence(quiet_tach, X, seed=3)
    np.testing.assert_array_equal(no_ripple[:, [0, 1, 2, 4]], base[:, [0, 1, 2, 4]])
    assert not np.array_equal(measure_sequence(get_profile("paper"), X, seed=4), base)


# ---- all stages off is the nominal loop ---------------------------------------------------------
ALL_OFF = {"encoders.enabled": False, "potentiometer.enabled": False, "velocity.enabled": False,
           "tachometers.enabled": False, "dac.enabled": False}


def test_ideal_measures_the_exact_state():
    X = np.random.default_rng(0).normal(size=(500, 6)) * 5
    for cfg in (get_profile("ideal"), get_profile("paper", ALL_OFF)):
        np.testing.assert_array_equal(measure_sequence(cfg, X, seed=1), X)


@pytest.mark.parametrize("name", ["pd", "c4"])
def test_with_every_stage_disabled_the_loop_is_exactly_ideal(plant, name):
    ctrl = get_controller(name)
    sim = SimConfig(T=2.0).resolved(get_profile("ideal"))
    ref = make_reference(1).sample(sim.T, sim.Ts)
    runs = []
    for cfg in (get_profile("ideal"), get_profile("paper", ALL_OFF)):
        A = cfg.to_array(plant, sim.Ts, sim.substeps)
        runs.append(run_batch(ctrl.cid, ctrl.to_si(ctrl.gains("paper", 1)), ctrl.options_array(),
                              plant_array(plant), ctrl.belief_array(), A, ref, np.zeros(6), [0, 1], sim))
    np.testing.assert_array_equal(runs[0].err, runs[1].err)
    np.testing.assert_array_equal(runs[0].cmd, runs[1].cmd)
    np.testing.assert_array_equal(runs[0].err[0], runs[0].err[1])  # no randomness at all


# ---- profiles and overrides ------------------------------------------------------------------------
#            enc    pot    vel    tach   clip   burst  ripple dac    delay   fric   mism
CASES = {
    "ideal": (False, False, False, False, True, True, True, False, 0.0, False, False),
    "paper": (True, True, True, True, True, True, True, True, 0.0, False, False),
    "realistic": (True, True, True, True, True, True, True, True, 0.0, True, True),
    "all_mm_fr": (True, True, True, True, True, True, True, True, 0.0, True, True),
    "all_noburst": (True, True, True, True, True, False, True, True, 0.0, False, False),
    "all_nosat": (True, True, True, True, False, True, True, True, 0.0, False, False),
    "all_nosat_mm_fr": (True, True, True, True, False, True, True, True, 0.0, True, True),
    "enc": (True, False, False, False, True, True, True, False, 0.0, False, False),
    "pot": (False, True, False, False, True, True, True, False, 0.0, False, False),
    "vel": (False, False, True, False, True, True, True, False, 0.0, False, False),
    "potvel": (False, True, True, False, True, True, True, False, 0.0, False, False),
    "tach": (False, False, False, True, True, True, True, False, 0.0, False, False),
    "tach_sat": (False, False, False, True, True, True, False, False, 0.0, False, False),
    "dac": (False, False, False, False, True, True, True, True, 0.0, False, False),
    "delay05": (False, False, False, False, True, True, True, False, 0.5e-3, False, False),
    "delay1": (False, False, False, False, True, True, True, False, 1e-3, False, False),
    "friction": (False, False, False, False, True, True, True, False, 0.0, True, False),
    "mismatch": (False, False, False, False, True, True, True, False, 0.0, False, True),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_case_of_section_6_is_a_profile(name, plant):
    c = get_profile(name)
    t = c.tachometers
    got = (c.encoders.enabled, c.potentiometer.enabled, c.velocity.enabled, t.enabled, t.clip,
           t.burst_v > 0, t.ripple > 0 and t.noise_v > 0, c.dac.enabled, c.delay_s,
           c.friction is not None, c.mismatch is not None)
    assert got == CASES[name]
    assert c.saturation == (7.5, 7.5) and c.name == name
    c.to_array(plant)  # packs


def test_profile_names_cover_the_cases():
    assert set(CASES) <= set(profile_names())


def test_overrides_from_python_strings_and_files(tmp_path):
    over = parse_overrides(["tachometers.clip=false", "pot.sigma=1e-3", "delay_s=5e-4",
                            "mismatch.factors=[1.1, 0.9, 1, 1]", "friction.Fc=0.5", "dac=null",
                            "velocity.cutoff_hz=.inf"])
    assert over["tachometers.clip"] is False and over["dac"] is None
    c = get_profile("paper", over)
    assert not c.tachometers.clip and c.potentiometer.sigma == 1e-3 and c.delay_s == 5e-4
    assert c.mismatch.factors == (1.1, 0.9, 1, 1) and c.friction.Fc == (0.5, 0.5)
    assert not c.dac.enabled and c.velocity.alpha(1e-3) == 1.0
    assert c.name.startswith("paper[")
    assert get_profile("ideal", {"potentiometer.sigma": 1e-3}).potentiometer.enabled  # naming enables
    assert not get_profile("ideal", {"pot.sigma": 1e-3, "pot.enabled": False}).potentiometer.enabled
    assert get_profile(get_profile("paper"), {"tachometers": None}).tachometers.enabled is False
    f = tmp_path / "mine.yaml"
    f.write_text("base: paper\ntachometers: {clip: false}\ndelay_s: 1e-3\n")
    c2 = get_profile(str(f))
    assert not c2.tachometers.clip and c2.delay_s == 1e-3 and c2.encoders.enabled
    assert get_profile({"base": "ideal", "dac": {}}).dac.enabled


def test_cli_arguments_select_a_profile_with_overrides():
    parser = argparse.ArgumentParser()
    add_artefact_arguments(parser)
    args = parser.parse_args(["--artefacts", "realistic", "--artefact-set", "tach.clip=false",
                              "--artefact-set", "mismatch.spread=0.2"])
    c = artefacts_from_args(args)
    assert c.friction is not None and not c.tachometers.clip and c.mismatch.spread == 0.2
    assert artefacts_from_args(parser.parse_args([])).name == "paper"


@pytest.mark.parametrize("over, match", [
    ({"tachometers.gain": 1.0}, "unknown parameter of artefact stage 'tachometers'"),
    ({"tachy.clip": False}, "unknown artefact stage or setting 'tachy'"),
    ({"delay_s": 0.33e-3}, "multiple of the substep"),
    ({"potentiometer.sigma": -1.0}, "must be finite and >= 0"),
])
def test_bad_overrides_are_clear_errors(over, match, plant):
    with pytest.raises(ValueError, match=match):
        get_profile("paper", over).to_array(plant)


def test_bad_profile_names_and_override_strings():
    with pytest.raises(ValueError, match="unknown artefact profile 'papr'.*allowed"):
        get_profile("papr")
    with pytest.raises(ValueError, match="must look like stage.param=value"):
        parse_overrides(["tachometers.clip"])


# ---- reference results (section 7), through the batched evaluator -----------------------------------
# The env reproduces these lanes bit for bit (tests/test_capri_gym/env/test_env.py). Tolerance of
# section 7.5: means over the seeds to 1 % (plus half a unit of the printed last digit); failures
# for the same seeds.
# The tables were made with the spec's reference integrator (RK4, 10 substeps); the default of 2
# substeps agrees with it to 1e-6 rad deterministically, but with sensors on that difference
# flips quantiser decisions and the runs then differ by the noise (section 4), beyond 1 % in a
# few fragile entries (peaks). So these checks run the reference integrator.
REFERENCE_SIM = SimConfig(substeps=10)


def _mean_metrics(name, traj, gains, profile, seeds):
    m = rollout_batch(name, gains, traj, np.asarray(seeds), artefacts=profile, sim=REFERENCE_SIM).metrics
    ok = ~m["failed"]
    return {k: float(np.mean(v[ok])) if ok.any() else None for k, v in m.items()}, int((~ok).sum())


def _close(value, printed, rel=0.01):
    """Within ``rel`` of the printed value plus half a unit of its last printed digit."""
    significant = len(f"{printed:.3g}".replace(".", "").lstrip("0"))
    half_unit = 0.5 * 10 ** (math.floor(math.log10(abs(printed))) - significant + 1)
    return abs(value - printed) <= rel * abs(printed) + half_unit


X = None  # failed in every seed
#  controller: {(traj, gains): (err2, err1, failures of 8)}   capri-artefacts.md 7.4, case (c)
TABLE_74_C = {
    "pd": {(1, 1): (226, 1.67, 0), (2, 2): (5280, 3.55, 0), (2, 1): (2140, 6.11, 4),
           (3, 3): (99.2, 22.5, 0)},
    "sli": {(1, 1): (34.8, 0.442, 0), (2, 2): (257, 0.783, 7), (2, 1): (299, 0.485, 0),
            (3, 3): (81.6, 13.7, 0)},
    "spb": {(1, 1): (22.7, 1.28, 0), (2, 2): (137, 1.05, 0), (3, 3): (81.0, 24.5, 0)},
    "c1": {(1, 1): (X, X, 8), (2, 2): (939, 25.2, 0), (3, 3): (390, 221, 0), (3, 1): (271, 225, 0)},
    "c3": {(1, 1): (188, 12.7, 0), (2, 2): (13.7, 1.50, 0), (2, 1): (66.2, 2.16, 0),
           (3, 3): (142, 45.1, 0)},
    "c4": {(1, 1): (9.30, 2.22, 0), (2, 2): (5.59, 1.43, 0), (2, 1): (2.88, 1.37, 0),
           (3, 3): (65.4, 40.7, 0)},
    "c2": {(1, 1): (X, X, 8), (2, 2): (X, X, 8), (3, 3): (X, X, 8)},
}
BISTABLE = {("pd", 2, 1), ("sli", 2, 2)}  # only the failure fraction is reproducible (7.5)


@pytest.mark.parametrize("name", sorted(TABLE_74_C))
def test_section_7_4_case_c_tables_1_2_layout(name):
    for (traj, g), (err2, err1, failures) in TABLE_74_C[name].items():
        m, failed = _mean_metrics(name, traj, f"paper:{g}", "paper", range(8))
        if (name, traj, g) in BISTABLE:
            assert abs(failed - failures) <= 3, (traj, g)
            continue
        assert failed == failures, (traj, g)
        if err2 is not None:
            assert _close(m["err2"], err2) and _close(m["err1"], err1), (traj, g, m["err2"], m["err1"])


#  controller: (err1, err2) on trajectory 1, seeds 0-7 (7.1); None = fails in 8/8
TABLE_71 = {
    "realistic": {"pd": (1.58, 237), "sli": (0.357, 33.2), "spb": (1.01, 40.7), "c1": None,
                  "c3": (19.9, 628), "c4": (1.45, 3.03)},
    "all_nosat_mm_fr": {"pd": (1.45, 228), "sli": (0.0291, 37.1), "spb": (0.241, 35.8),
                        "c1": (0.196, 73.1), "c3": (0.124, 9.34), "c4": (0.315, 7.06)},
}


@pytest.mark.parametrize("profile", sorted(TABLE_71))
def test_section_7_1_cases_d_and_d_prime_on_trajectory_1(profile):
    for name, row in TABLE_71[profile].items():
        m, failed = _mean_metrics(name, 1, "paper", profile, range(8))
        assert failed == (8 if row is None else 0), name
        if row is not None:
            assert _close(m["err1"], row[0]) and _close(m["err2"], row[1]), (name, m["err1"], m["err2"])


#  controller: Ic2 RMS, Ic2 peak, chattering Ic2, Ic2 > 50 Hz RMS, chattering Ic1 (7.2, case (c))
TABLE_72_C = {"pd": (0.553, 2.23, 0.0138, 0.0198, 0.076), "sli": (0.463, 1.82, 0.0336, 0.0502, 0.141),
              "spb": (0.460, 1.97, 0.0425, 0.0473, 0.105), "c3": (0.758, 7.21, 0.243, 0.324, 0.104),
              "c4": (0.424, 1.39, 0.104, 0.091, 0.052)}


@pytest.mark.parametrize("name", sorted(TABLE_72_C))
def test_section_7_2_inputs_on_trajectory_1_case_c(name):
    m, failed = _mean_metrics(name, 1, "paper", "paper", range(8))
    assert failed == 0
    got = (m["ic_rms2"], m["ic_peak2"], m["chattering2"], m["hf_rms2"], m["chattering1"])
    for value, printed in zip(got, TABLE_72_C[name]):
        assert _close(value, printed), (got, TABLE_72_C[name])
    assert m["sat_frac2"] == (pytest.approx(0.015, abs=5e-4) if name == "c3" else 0.0)


#  profile: err2 of PD, SLI, SPB, C1, C3, C4 on trajectory 1 (7.3; None = fails in 4/4)
TABLE_73 = {
    "enc": (220, 36.6, 17.8, 0.00389, 0.00115, 0.00311),
    "pot": (220, 36.6, 17.8, 0.034, 0.0068, 0.0078),
    "vel": (220, 36.6, 17.8, 1.82, 0.264, 0.761),
    "potvel": (220, 36.6, 17.8, 1.75, 0.256, 0.776),
    "tach": (226, 34.8, 23.0, None, 453, 10.1),
    "tach_sat": (226, 34.8, 23.4, None, 514, 10.2),
    "dac": (220, 36.6, 17.8, 0.00365, 0.00115, 0.00316),
    "delay05": (221, 37.1, 18.5, 0.0147, 0.00506, 0.0133),
    "delay1": (223, 37.4, 19.2, 0.0346, 0.0109, 0.0291),
    "friction": (211, 32.7, 13.9, 61.9, 6.13, 6.40),
    "mismatch": (260, 47, 36, 8.9, 3.1, 1.75),
}


@pytest.mark.parametrize("profile", sorted(TABLE_73))
def test_section_7_3_each_stage_alone(profile):
    seeds = range(4) if any(get_profile(profile).random_stages) or profile == "mismatch" else [0]
    for name, printed in zip(("pd", "sli", "spb", "c1", "c3", "c4"), TABLE_73[profile]):
        m, failed = _mean_metrics(name, 1, "paper", profile, seeds)
        assert failed == (len(seeds) if printed is None else 0), name
        if printed is None:
            continue
        # err2 below 0.01 sits on the quantisers' limit cycles: a 1e-12 change of the DAC step
        # moves C1's 0.0036 by 4 %, so these entries get 5 % (section 7.5's "threshold decisions")
        assert _close(m["err2"], printed, rel=0.05 if printed < 0.01 else 0.01), (name, m["err2"], printed)
