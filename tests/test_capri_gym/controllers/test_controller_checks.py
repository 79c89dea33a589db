"""Checks 8-11 of capri-model.md section 12: the controllers on the nominal plant.

Continuous time (items 8-10): the Python policy is evaluated inside a scipy ``solve_ivp``
ODE (DOP853), from p12(0) = p22(0) = 0.4 rad, without saturation, belief = plant. The
reference is the trajectory's piecewise degree-5 Taylor expansion on a 20 us grid
(:class:`TaylorReference`): within each cell its orders 0..4 are exact derivatives of one
another, which the Lyapunov algebra needs, and it agrees with the trajectory to < 1e-9
relative in orders 0..3 and ~4e-6 in order 4; it is ~30x cheaper to evaluate than the
closed-form reference at a scalar time.

Sampled (items 10-11): the compiled core at 1 ms ZOH through :func:`capri_gym.rollout_batch`.
"""

import math
from functools import cache

import numpy as np
import pytest
from _nominal import rollout, rollout_batch
from scipy.integrate import solve_ivp

from capri_gym import get_controller
from capri_gym.model import PlantParams, plant_array
from capri_gym.model.dynamics import _accel
from capri_gym.rollout import OFFSET_X0
from capri_gym.sim import SimConfig
from capri_gym.trajectories import make_reference

T_CT = 3.0  # continuous-time horizon (s)



class TaylorReference:
    """[p11d, p12d] orders 0..4 from the degree-5 Taylor polynomial at the left grid node."""

    def __init__(self, ref, T, dt=2e-5):
        n = int(round(T / dt)) + 2
        self.dt = dt
        self.R = np.ascontiguousarray(np.moveaxis(ref(np.arange(n) * dt)[:, :6], -1, 0))  # (n, 2, 6)
        self.inv_fact = np.array([1.0 / math.factorial(i) for i in range(6)])
        self.M = np.zeros((6, 5))

    def __call__(self, t):
        j = int(t / self.dt)
        p = (t - j * self.dt) ** np.arange(6) * self.inv_fact
        for m in range(5):
            self.M[m:, m] = p[: 6 - m]
        return self.R[j] @ self.M


@cache
def closed_loop(name, traj, rtol=1e-9):
    """Continuous-time closed loop of controller ``name`` with its own gains on ``traj``."""
    ctrl = get_controller(name).bind("paper", traj)
    ref = TaylorReference(make_reference(traj), T_CT)
    P = plant_array(PlantParams.default())

    def rhs(t, x):
        tau = ctrl(t, x, ref(t))  # the Python policy
        return (x[3], x[4], x[5]) + _accel(P, x[0], x[1], x[2], x[3], x[4], x[5], tau[0], tau[1])

    sol = solve_ivp(rhs, (0.0, T_CT), OFFSET_X0, method="DOP853", rtol=rtol, atol=1e-12,
                    dense_output=True)
    assert sol.success
    return ctrl, ref, sol


def signals(name, traj, ts, rtol=1e-9):
    """States (n, 6), reference blocks (n, 2, 5) and the law's signals along the solution."""
    ctrl, ref, sol = closed_loop(name, traj, rtol)
    X = sol.sol(ts).T
    R = np.array([ref(t) for t in ts])
    sig = [ctrl.signals(t, x, r) for t, x, r in zip(ts, X, R)]
    return X, R, {k: np.array([s[k] for s in sig]) for k in sig[0]}


def lyapunov_rate(name, ctrl, X, R, S):
    """The V' formula of sections 8.6-8.8 from the law's signals."""
    g = ctrl.to_si(np.array(ctrl.bound))
    k = ctrl.belief.k
    pt = X[:, 2] - S["p22d"]
    if name == "c2":
        lb2, lb3, kd11, kd22 = g[2], g[3], g[4], g[5]
        return (-(ctrl.kc_value / k) * (kd11 * S["s11"] ** 2 + kd22 * S["s12"] ** 2)
                - lb2 * pt**2 - lb3 * S["aux"] ** 2)
    if name == "c3":
        lb2, lb3, kd11, kd22 = g[2], g[3], g[4], g[5]
        return -kd11 * S["s11"] ** 2 - kd22 * S["s12"] ** 2 - k * lb2 * pt**2 - k * lb3 * S["aux"] ** 2
    lam2, kd11, kd22, kd33 = g[1], g[2], g[3], g[4]
    e12 = X[:, 1] - R[:, 1, 0]
    return (-kd11 * S["s11"] ** 2 - kd22 * S["s12"] ** 2 - kd33 * S["aux"] ** 2
            - lam2 * k * (e12 - pt) ** 2)


# ---- item 8: p22d' and p22d'' by inversion ------------------------------------------------------
@pytest.mark.parametrize("name", ["c1", "c3", "c4"])
@pytest.mark.parametrize("traj", [1, 2, 3])
def test_p22d_derivatives_by_inversion_match_numerical_derivatives(name, traj):
    ts = np.linspace(0.01, T_CT - 0.01, 300)
    h = 1e-5
    _, _, S = signals(name, traj, ts)
    _, _, Sp = signals(name, traj, ts + h)
    _, _, Sm = signals(name, traj, ts - h)
    d1 = (Sp["p22d"] - Sm["p22d"]) / (2 * h)
    d2 = (Sp["dp22d"] - Sm["dp22d"]) / (2 * h)
    assert np.abs(d1 - S["dp22d"]).max() / np.abs(S["dp22d"]).max() < 1e-4
    assert np.abs(d2 - S["ddp22d"]).max() / np.abs(S["ddp22d"]).max() < 1e-4
    H = 1e-4  # the second difference of p22d itself
    _, _, Spp = signals(name, traj, ts + H)
    _, _, Smm = signals(name, traj, ts - H)
    dd = (Spp["p22d"] - 2 * S["p22d"] + Smm["p22d"]) / H**2
    assert np.abs(dd - S["ddp22d"]).max() / np.abs(S["ddp22d"]).max() < 1e-4


# ---- item 9: Lyapunov functions of C2, C3, C4 -------------------------------------------------
@pytest.mark.parametrize("name", ["c2", "c3", "c4"])
@pytest.mark.parametrize("traj", [1, 2, 3])
def test_V_is_non_increasing_its_rate_matches_the_formula_and_the_errors_vanish(name, traj):
    ctrl, ref, sol = closed_loop(name, traj)
    ts = np.arange(0.0, T_CT + 1e-9, 1e-3)
    X, R, S = signals(name, traj, ts)
    V = S["V"]
    assert np.diff(V).max() / V[0] < 1e-9
    h, idx = 1e-6, slice(5, None, 10)
    _, _, Sp = signals(name, traj, ts[idx] + h)
    _, _, Sm = signals(name, traj, ts[idx] - h)
    numeric = (Sp["V"] - Sm["V"]) / (2 * h)
    formula = lyapunov_rate(name, ctrl, X[idx], R[idx], {k: v[idx] for k, v in S.items()})
    assert np.abs(numeric - formula).max() / np.abs(formula).max() < 2e-3
    late = ts >= 2.4
    assert np.abs(X[late, :2] - R[late, :, 0]).max() < 1e-6


@pytest.mark.parametrize(("name", "V0"), [("c2", 8.696e6), ("c3", 2.419e4), ("c4", 0.6838)])
def test_initial_lyapunov_values(name, V0):
    ctrl = get_controller(name).bind("paper", 1)
    assert ctrl.signals(0.0, OFFSET_X0, make_reference(1))["V"] == pytest.approx(V0, rel=1e-3)


# ---- item 10: C1's motor error is the designed second-order response ------------------------------
@pytest.mark.parametrize(("traj", "zeta"), [(1, 0.989), (2, 0.989), (3, 0.988)])
def test_c1_motor_error_is_the_analytic_second_order_solution(traj, zeta):
    ctrl, _, _ = closed_loop("c1", traj)
    _, _, k1, k2, _, _ = ctrl.to_si(np.array(ctrl.bound))
    J22 = ctrl.belief.J22
    wn, z = math.sqrt(k1 / J22), k2 / (2 * math.sqrt(k1 * J22))
    assert z == pytest.approx(zeta, abs=5e-4)
    ts = np.linspace(0.0, T_CT, 3001)
    X, _, S = signals("c1", traj, ts)
    pt = X[:, 2] - S["p22d"]
    e0, de0 = pt[0], X[0, 5] - S["dp22d"][0]
    wd = wn * math.sqrt(1 - z * z)
    analytic = np.exp(-z * wn * ts) * (e0 * np.cos(wd * ts) + (de0 + z * wn * e0) / wd * np.sin(wd * ts))
    assert np.abs(pt - analytic).max() / np.abs(pt).max() < 1e-7


# ---- item 10: sampled convergence at 1 ms -----------------------------------------------------------
RMS_E12 = {  # section 12 item 10, rad: traj 1, 2, 3
    "c1": (1.97e-4, 3.33e-3, 4.59e-4),
    "c3": (1.06e-4, 8.99e-4, 1.15e-4),
    "c4": (1.77e-4, 1.98e-4, 8.5e-5),
    "pd": (4.69e-2, 2.30e-1, 2.33e-2),
    "sli": (1.91e-2, 4.81e-2, 1.33e-2),
    "spb": (1.33e-2, 3.54e-2, 2.97e-2),
}


@pytest.mark.parametrize("name", list(RMS_E12))
@pytest.mark.parametrize("traj", [1, 2, 3])
def test_sampled_convergence_from_the_offset(name, traj):
    b = rollout_batch(name, "paper", traj=traj, x0="offset", saturation=None, record_full=True)
    assert not b.diverged[0]
    rms = b.metrics["rms_e12"][0]
    expected = RMS_E12[name][traj - 1]
    assert expected / 2 < rms < 2 * expected
    if name in ("c1", "c3", "c4"):
        assert rms < 5e-3
        V = b.result.full[0, :-1, 16]
        assert V[10000:].max() / V[0] < 1e-3


# ---- item 11: the reference values of section 11 ---------------------------------------------------
SECTION_11 = [  # controller, traj, gains, saturation, err1, err2 (1e-4 rad^2 s)
    ("pd", 1, "paper", (7.5, 7.5), 1.384, 219.5),
    ("pd", 2, "paper", (7.5, 7.5), 3.582, 5284),
    ("pd", 2, "paper:1", None, 4.688, 1486),
    ("pd", 3, "paper", (7.5, 7.5), 0.297, 54.4),
    ("sli", 1, "paper", (7.5, 7.5), 0.00234, 36.6),
    ("sli", 2, "paper", (7.5, 7.5), 0.0632, 232),
    ("sli", 2, "paper:1", (7.5, 7.5), 0.0190, 252),
    ("sli", 3, "paper", (7.5, 7.5), 0.00908, 17.8),
    ("spb", 1, "paper", (7.5, 7.5), 0.0371, 17.8),
    ("spb", 2, "paper", (7.5, 7.5), 0.178, 125),
    ("spb", 3, "paper", (7.5, 7.5), 0.242, 88.0),
]
FLEXIBLE_11 = {  # printed to two digits in section 11: checked to 10 %
    ("c1", 1): (1.8e-4, 0.0039), ("c1", 2): (9.5e-4, 1.11), ("c1", 3): (8.9e-5, 0.021),
    ("c3", 1): (1.2e-4, 0.0011), ("c3", 2): (1.9e-4, 0.081), ("c3", 3): (8.4e-5, 0.0013),
    ("c4", 1): (2.7e-4, 0.0031), ("c4", 2): (7.6e-4, 0.0039), ("c4", 3): (1.9e-4, 0.0007),
}


@pytest.mark.parametrize(("name", "traj", "gains", "saturation", "err1", "err2"), SECTION_11)
def test_rigid_controllers_reproduce_section_11(name, traj, gains, saturation, err1, err2):
    r = rollout(name, traj=traj, gains=gains, saturation=saturation)
    assert not r.diverged
    assert r.err1 == pytest.approx(err1, rel=0.05) and r.err2 == pytest.approx(err2, rel=0.05)
    assert r.err2_si == pytest.approx(r.err2 * 1e-4)


@pytest.mark.parametrize(("name", "traj"), list(FLEXIBLE_11))
def test_flexible_controllers_reproduce_section_11(name, traj):
    r = rollout(name, traj=traj)
    err1, err2 = FLEXIBLE_11[(name, traj)]
    assert r.err1 == pytest.approx(err1, rel=0.1) and r.err2 == pytest.approx(err2, rel=0.1)


def test_pd_traj2_with_traj1_gains_saturates():
    r = rollout("pd", traj=2, gains="paper:1")
    assert r.err1 == pytest.approx(274, rel=0.05) and r.err2 == pytest.approx(5.8e4, rel=0.05)
    assert r.metrics["sat_frac2"] == pytest.approx(0.86, abs=0.03)


def test_c2_with_c3s_gains_diverges_at_1ms_and_converges_at_0p2ms():
    fast = rollout("c2", traj=1, saturation=None)
    assert fast.diverged and 0.1 < fast.t_diverged < 0.3
    sim = SimConfig(Ts=2e-4, substeps=2)
    slow = rollout("c2", traj=1, saturation=None, T=5.0, sim=sim)
    assert not slow.diverged and slow.rms_e12 < 1e-3
    assert rollout("c2", traj=1, saturation=None, T=5.0, sim=SimConfig(Ts=5e-4, substeps=5)).diverged
    assert not rollout("c2", traj=1, kc=50.0).diverged  # kc = k: converges at 1 ms
