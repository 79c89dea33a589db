"""The compiled core: open loop, batched lanes, divergence, and the integrator (check 6)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from capri_gym.artefacts import get_profile
from capri_gym.controllers import get_controller
from capri_gym.controllers.dispatch import evaluate_law as _law
from capri_gym.controllers.laws import NO
from capri_gym.model import accelerations, plant_array
from capri_gym.sim import SimConfig, open_loop, run_batch
from capri_gym.sim.core import ANGLE_BOUND, OK
from capri_gym.trajectories import make_reference

CID_PD = get_controller("pd").cid

PD_GAINS = 0.25 * np.array([1500.0, 250.0, 30.0, 5.0])  # Table 3, trajectory 1, link-side SI


def _batch(plant, gains, seeds, profile="paper", T=2.0, substeps=10, x0=None, record_full=False):
    sim = SimConfig(T=T, substeps=substeps)
    P = plant_array(plant)
    A = get_profile(profile).to_array(plant, sim.Ts, sim.substeps)
    ref = make_reference(1).sample(sim.T, sim.Ts)
    x0 = np.zeros(6) if x0 is None else x0
    return run_batch(CID_PD, gains, np.zeros(NO), P, P, A, ref, x0, seeds, sim, record_full)


def test_batched_lanes_equal_lanes_run_one_at_a_time_bit_for_bit(plant):
    rng = np.random.default_rng(1)
    gains = PD_GAINS * rng.uniform(0.5, 1.5, (6, 4))
    seeds = np.arange(6) + 11
    batch = _batch(plant, gains, seeds, record_full=True)
    assert np.all(batch.status == OK)
    for i in range(6):
        one = _batch(plant, gains[i], [seeds[i]], record_full=True)
        np.testing.assert_array_equal(one.err[0], batch.err[i])
        np.testing.assert_array_equal(one.cmd[0], batch.cmd[i])
        np.testing.assert_array_equal(one.full[0], batch.full[i])
    # Different seeds do give different noise; the same seed the same.
    assert not np.array_equal(batch.err[0], batch.err[1])
    again = _batch(plant, gains, seeds)
    np.testing.assert_array_equal(again.err, batch.err)


def test_a_diverging_lane_stops_with_a_flag_and_the_others_go_on(plant):
    gains = np.array([PD_GAINS, -50 * PD_GAINS, PD_GAINS])  # negative gains: unstable
    res = _batch(plant, gains, [0, 1, 2], profile="ideal", T=5.0)
    assert list(res.status == OK) == [True, False, True]
    assert res.reasons()[1] != "" and 0 < res.t_end[1] < 5.0
    k = int(round(res.t_end[1] / 1e-3))
    assert np.all(np.isfinite(res.err[1, :k])) and np.all(np.isnan(res.err[1, k:]))
    assert np.all(np.isfinite(res.err[[0, 2]]))
    assert res.t_end[0] == pytest.approx(5.0)


def test_angle_bound_is_configurable(plant):
    sim = SimConfig(T=1.0, max_angle=0.05, substeps=2)
    P = plant_array(plant)
    A = get_profile("ideal").to_array(plant)
    ref = make_reference(1).sample(sim.T, sim.Ts)
    res = run_batch(CID_PD, PD_GAINS, np.zeros(NO), P, P, A, ref, np.zeros(6), [0], sim)
    assert res.status[0] == ANGLE_BOUND and res.reasons() == ["angle bound exceeded"]


def test_run_batch_rejects_wrong_shapes(plant):
    sim = SimConfig(T=0.1, substeps=2)
    P = plant_array(plant)
    A = get_profile("ideal").to_array(plant)
    ref = make_reference(1).sample(sim.T, sim.Ts)
    with pytest.raises(ValueError, match="gains must have shape"):
        run_batch(CID_PD, np.ones((3, 4)), np.zeros(NO), P, P, A, ref, np.zeros(6), [0, 1], sim)
    with pytest.raises(ValueError, match="ref must have shape"):
        run_batch(CID_PD, PD_GAINS, np.zeros(NO), P, P, A, ref[:-1], np.zeros(6), [0], sim)
    with pytest.raises(ValueError, match="x0 must be finite"):
        run_batch(CID_PD, PD_GAINS, np.zeros(NO), P, P, A, ref, np.full(6, np.nan), [0], sim)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        run_batch(CID_PD, PD_GAINS, np.zeros(NO), P, P, A, ref, np.zeros(6), [-1], sim)
    with pytest.raises(ValueError, match=r"substeps must be None \(auto\) or an integer"):
        SimConfig(substeps=0)
    with pytest.raises(ValueError, match="multiple of Ts"):
        SimConfig(T=1.0005)


def test_auto_substeps_follow_friction_and_delay():
    assert SimConfig().resolved(get_profile("paper")).substeps == 2
    assert SimConfig().resolved(get_profile("realistic")).substeps == 6  # friction
    assert SimConfig().resolved(get_profile("delay05")).substeps == 2
    assert SimConfig(substeps=10).resolved(get_profile("realistic")).substeps == 10
    odd = get_profile("paper", {"delay_s": 3e-4})
    assert SimConfig().resolved(odd).substeps == 10  # the first count whose substep divides 0.3 ms
    with pytest.raises(ValueError, match="needs SimConfig.substeps set"):
        _batch_unresolved()


def _batch_unresolved():
    from capri_gym.model import PlantParams

    plant = PlantParams.default()
    sim = SimConfig(T=0.1)
    P = plant_array(plant)
    A = get_profile("ideal").to_array(plant)
    ref = make_reference(1).sample(sim.T, sim.Ts)
    run_batch(CID_PD, PD_GAINS, np.zeros(NO), P, P, A, ref, np.zeros(6), [0], sim)


def test_open_loop_validates_and_starts_at_x0(plant):
    x0 = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
    xs = open_loop(plant, x0, np.zeros((3, 2)))
    assert xs.shape == (4, 6) and np.array_equal(xs[0], x0)
    with pytest.raises(ValueError, match=r"taus must have shape \(n, 2\)"):
        open_loop(plant, x0, np.zeros(3))
    with pytest.raises(ValueError, match=r"x0 must have shape \(6,\)"):
        open_loop(plant, np.zeros(5), np.zeros((3, 2)))


def _sampled_loop_dop853(plant, cid, gains, ref, x0, n_periods, Ts=1e-3, o=None):
    """Reference solution: the same sampled law, each held period integrated by DOP853."""
    P = plant_array(plant)
    o = np.zeros(NO) if o is None else o
    x = x0.copy()
    states = [x.copy()]
    for k in range(n_periods):
        r = ref[k]
        tau1, tau2, _ = _law(cid, gains, o, P, x, r)
        tau = np.clip([tau1, tau2], -7.5, 7.5)

        def f(_t, s, tau=tau):
            return np.concatenate([s[3:], accelerations(plant, s, tau)])

        x = solve_ivp(f, (0, Ts), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        states.append(x.copy())
    return np.array(states)


@pytest.mark.parametrize("name", ["pd", "c4"])
def test_check6_rk4_agrees_with_dop853_over_2s_of_closed_loop(plant, name):
    """Spec check 6: C4 (and PD), trajectory 1, 0.4 rad offset, 10 RK4 substeps vs DOP853."""
    from capri_gym import rollout
    ctrl = get_controller(name)
    x0 = np.array([0.0, 0.4, 0.4, 0.0, 0.0, 0.0])
    sim = SimConfig(T=2.0, substeps=10)
    ref = make_reference(1).sample(sim.T, sim.Ts)
    res = rollout(ctrl, traj=1, T=2.0, x0="offset", artefacts="ideal", sim=sim)
    exact = _sampled_loop_dop853(plant, ctrl.cid, ctrl.to_si(ctrl.gains("paper", 1)), ref, x0,
                                 sim.n_steps, o=ctrl.options_array())
    assert np.max(np.abs(res.x[:, :3] - exact[:, :3])) < 1e-9


def test_saturation_fraction_uses_each_joints_limit(plant):
    """With 7.5/4.75 N m the joint-2 fraction counts commands above 1.52 A, not 2.4 A."""
    from capri_gym import rollout

    sym = rollout("pd", traj=2, gains="paper:1", artefacts="ideal", T=4.0)
    asym = rollout("pd", traj=2, gains="paper:1", artefacts="ideal", T=4.0, saturation=(7.5, 4.75))
    ic2 = np.abs(asym.ic[:, 1])
    assert asym.metrics["sat_frac2"] == pytest.approx(np.mean(ic2 > 4.75 / plant.torque_per_amp))
    assert asym.metrics["sat_frac2"] > sym.metrics["sat_frac2"]
