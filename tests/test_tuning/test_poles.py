"""Stage 1 of ``tune``: structured pole placement (tuning/poles.py, issue 7).

Oracles: the closed-loop state matrices of the single-link loops built here numerically from
the control laws of capri-model.md section 8 (written out independently of the module's
polynomials), and the compiled laws of capri_gym.controllers linearised with h = 0, where
the two joints decouple exactly into the loops of the derivation.
"""

import math

import numpy as np
import pytest

from capri_gym.controllers import gain_spec, get_controller
from capri_gym.controllers.dispatch import evaluate_law
from capri_gym.model.dynamics import P_H
from tuning.poles import CONTROLLERS, closed_loop_poles, format_report, initial_gains

SUPPORTED = ("pd", "sli", "spb", "c1")
UNSUPPORTED = ("c2", "c3", "c4")


def paper(controller):
    spec = gain_spec(controller)
    return spec.as_dict(spec.paper_values(1))


def si(controller, gains, gain_scale=0.25):
    torque = {g.name: g.torque for g in gain_spec(controller).gains}
    return {n: v * (gain_scale if torque[n] else 1.0) for n, v in gains.items()}


# ---- the laws restricted to one loop, as state feedback (section 8, link 1 fixed) ----------
def _tau2(controller, g, p, x, gain_scale=0.25):
    """tau2 at joint-2 state x = [p12, p22, p12', p22'] with zero reference."""
    q, th, dq, dth = x
    d22, J22, k = p.d22, p.J22, p.k
    jr = d22 + J22
    a12, j12 = -k * (q - th) / d22, -k * (dq - dth) / d22  # the model's acceleration and jerk
    if controller == "pd":
        return -g["kp2"] * th - g["kd2"] * dth
    if controller == "sli":  # Slotine-Li on the motor variable
        return jr * (-g["lam2"] * dth) - g["kd22"] * (dth + g["lam2"] * th)
    if controller == "spb":
        return jr * (-g["lam2"] * dq) - g["kd22"] * (dq + g["lam2"] * q) + g["kp"] * (dq - dth)
    lam2, kd22 = g["lam2"], g["kd22"]
    s12, ds12, dds12 = dq + lam2 * q, a12 + lam2 * dq, j12 + lam2 * a12
    Y = d22 * (-lam2 * dq) - kd22 * s12
    dY = d22 * (-lam2 * a12) - kd22 * ds12
    ddY = d22 * (-lam2 * j12) - kd22 * dds12
    base = (0.0, 0.0, 0.0) if controller == "c4" else (q, dq, a12)
    p22d, dp22d, ddp22d = base[0] + Y / k, base[1] + dY / k, base[2] + ddY / k
    pt, dpt = th - p22d, dth - dp22d
    if controller == "c1":
        return J22 * ddp22d - g["k2"] * dpt - g["k1"] * pt + k * (th - q)
    if controller in ("c2", "c3"):
        kc = k / gain_scale if controller == "c2" else 1.0
        lb2, lb3 = g["lb2"], g["lb3"]
        return k * (th - q) + J22 * (ddp22d - (lb2 + lb3) * dpt - (1 + lb2 * lb3) * pt
                                     - kc * (lb3 * s12 + ds12))
    s22 = dpt + lam2 * pt  # c4
    return J22 * (ddp22d - lam2 * dpt) + k * p22d - g["kd33"] * s22


def joint2_matrix(controller, gains, p, gain_scale=0.25):
    g = si(controller, gains, gain_scale)
    A = np.zeros((4, 4))
    for j, e in enumerate(np.eye(4)):
        q, th, dq, dth = e
        spring = p.k * (q - th)
        A[:, j] = [dq, dth, -spring / p.d22, (_tau2(controller, g, p, e, gain_scale) + spring) / p.J22]
    return A


def joint1_matrix(controller, gains, p):
    g = si(controller, gains)
    if controller == "pd":
        row = [-g["kp1"], -g["kd1"]]
    else:  # tau1 = d11 q11r'' - kd11 s11 with e = p11
        row = [-g["kd11"] * g["lam1"], -p.d11 * g["lam1"] - g["kd11"]]
    return np.array([[0.0, 1.0], [row[0] / p.d11, row[1] / p.d11]])


def eig(A):
    return np.linalg.eigvals(A)


def same_poles(a, b, rtol=1e-6):
    a, b = np.sort_complex(np.asarray(a, complex)), list(np.asarray(b, complex))
    for z in a:  # greedy nearest match, robust to the order of conjugates
        i = int(np.argmin([abs(z - w) for w in b]))
        assert abs(z - b[i]) <= rtol * max(1.0, abs(z)), (a, b)
        b.pop(i)


# ---- the derivation ---------------------------------------------------------------------
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_polynomials_match_the_state_matrices_of_the_laws(controller, plant):
    gains = paper(controller)
    poles = closed_loop_poles(controller, gains, plant)
    same_poles(poles["joint1"], eig(joint1_matrix(controller, gains, plant)))
    same_poles(poles["joint2"], eig(joint2_matrix(controller, gains, plant)))


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_polynomials_match_the_compiled_laws_with_h_zero(controller, plant):
    """With h = 0 the 2-DOF closed loop of the real law is the two single-link loops."""
    ctrl = get_controller(controller)
    Pb = ctrl.belief_array()
    Pb[P_H] = 0.0
    g = np.array(list(si(controller, paper(controller)).values()))
    o, r = ctrl.options_array(), np.zeros((2, 5))

    def rhs(x):
        tau1, tau2, _ = evaluate_law(ctrl.cid, g, o, Pb, x, r)
        spring = plant.k * (x[1] - x[2])
        accel = [tau1 / plant.d11, -spring / plant.d22, (tau2 + spring) / plant.J22]
        return np.array([x[3], x[4], x[5], *accel])

    eps = 1e-6
    A = np.column_stack([(rhs(eps * e) - rhs(-eps * e)) / (2 * eps) for e in np.eye(6)])
    poles = closed_loop_poles(controller, paper(controller), plant)
    same_poles(eig(A), poles["joint1"] + poles["joint2"], rtol=1e-5)


def test_c1_factorises_into_its_cascade(plant):
    g = si("c1", paper("c1"))
    poles = closed_loop_poles("c1", paper("c1"), plant)["joint2"]
    quadratic = np.roots([plant.J22, g["k2"], g["k1"]])
    same_poles(poles, [-g["lam2"], -g["kd22"] / plant.d22, *quadratic])


def test_spb_paper_gains_give_the_slow_pole_of_the_spec(plant):
    """capri-model.md 8.3: slowest pole of the decoupled joint-2 loop at -1.2 1/s."""
    slowest = max(z.real for z in closed_loop_poles("spb", paper("spb"), plant)["joint2"])
    assert slowest == pytest.approx(-1.23, abs=0.01)


# ---- placement --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def placements():
    return {c: initial_gains(c) for c in CONTROLLERS}


@pytest.mark.parametrize("controller", SUPPORTED)
def test_placement_is_optimal_stable_and_within_bounds(controller, placements, plant):
    pl = placements[controller]
    assert pl.supported and pl.reason == ""
    assert pl.status == "optimal" and all(lp.status == "optimal" for lp in pl.loops)
    assert list(pl.gains) == list(gain_spec(controller).names)
    for gain in gain_spec(controller).gains:
        lo, hi = gain.bounds
        assert 0 < lo * (1 - 1e-7) <= pl.gains[gain.name] <= hi * (1 + 1e-7)
    same_poles(pl.achieved_poles["joint1"], eig(joint1_matrix(controller, pl.gains, plant)))
    same_poles(pl.achieved_poles["joint2"], eig(joint2_matrix(controller, pl.gains, plant)))
    assert all(z.real < 0 for loop in pl.achieved_poles.values() for z in loop)


@pytest.mark.parametrize("controller", SUPPORTED)
def test_report_is_consistent(controller, placements):
    pl = placements[controller]
    assert len(pl.target_poles["joint1"]) == 2 and len(pl.target_poles["joint2"]) == 4
    assert all(z.imag == 0 and z.real < 0 for loop in pl.target_poles.values() for z in loop)
    errors = [abs(a - t) / abs(t) for name in ("joint1", "joint2")
              for a, t in zip(pl.achieved_poles[name], pl.target_poles[name])]
    assert pl.max_rel_pole_error == pytest.approx(max(errors))
    for lp in pl.loops:  # the relaxation / convex optimum bounds the achieved objective
        assert lp.lower_bound <= lp.objective + 1e-9
    text = format_report(pl)
    assert "target" in text and "achieved" in text and "max rel pole error" in text


def test_default_targets_show_the_structural_limits(placements):
    assert placements["c1"].max_rel_pole_error < 1e-6  # C1: every real target within bounds
    for name in ("pd", "sli"):  # collocated PD on a flexible joint: never four real poles
        assert max(abs(z.imag) for z in placements[name].achieved_poles["joint2"]) > 1.0
        assert placements[name].max_rel_pole_error > 0.5
    spb = next(lp for lp in placements["spb"].loops if lp.loop == "joint2")
    assert spb.lower_bound < spb.objective  # the McCormick relaxation is not tight here


@pytest.mark.parametrize("controller, factors", [
    ("pd", {}),                                   # the paper's own (complex) poles
    ("sli", {"lam2": 1.1, "kd22": 0.9, "lam1": 1.2}),
    ("spb", {"kp": 0.8, "lam2": 1.1}),
    ("c1", {"k2": 1.2, "kd22": 0.9}),             # k2 raised: real cascade poles
])
def test_exactly_reachable_targets_recover_the_gains(controller, factors, plant):
    known = {n: v * factors.get(n, 1.0) for n, v in paper(controller).items()}
    targets = closed_loop_poles(controller, known, plant)
    pl = initial_gains(controller, target_poles=targets)
    assert pl.status == "optimal"
    assert pl.residual < 1e-5 and pl.max_rel_pole_error < 1e-4
    for name, value in known.items():
        assert pl.gains[name] == pytest.approx(value, rel=1e-4), name


def test_bounds_are_respected_when_they_bind(plant):
    pl = initial_gains("c1", bounds={"k1": (60.0, 80.0), "lam2": (1.0, 10.0)})
    assert pl.status == "optimal"
    assert 60.0 * (1 - 1e-7) <= pl.gains["k1"] <= 80.0 * (1 + 1e-7)
    assert pl.gains["lam2"] <= 10.0 * (1 + 1e-7)
    assert pl.max_rel_pole_error > 1e-3  # the default targets are no longer reachable


def test_speed_moves_the_targets():
    slow, fast = initial_gains("c1", speed=20.0), initial_gains("c1", speed=40.0)
    assert fast.target_poles["joint2"][0] == pytest.approx(2 * slow.target_poles["joint2"][0])
    assert fast.gains["k1"] > slow.gains["k1"]


@pytest.mark.parametrize("controller", UNSUPPORTED)
def test_unsupported_controllers_say_so_and_return_the_paper_gains(controller, placements, plant):
    pl = placements[controller]
    assert not pl.supported and pl.status == "unsupported"
    assert "trilinear" in pl.reason and "paper gains" in pl.reason
    assert pl.gains == pytest.approx(paper(controller))
    same_poles(pl.achieved_poles["joint2"], eig(joint2_matrix(controller, pl.gains, plant)))
    assert "not supported" in format_report(pl)


# ---- bad input --------------------------------------------------------------------------
def test_unknown_controller_lists_the_seven():
    with pytest.raises(ValueError, match="'c9'") as err:
        initial_gains("c9")
    assert all(name in str(err.value) for name in CONTROLLERS)


@pytest.mark.parametrize("speed", [0.0, -3.0, math.nan, math.inf])
def test_non_positive_speed_is_an_error(speed):
    with pytest.raises(ValueError, match=f"speed.*{speed!r}"):
        initial_gains("pd", speed=speed)


@pytest.mark.parametrize("bounds, match", [
    ({"kp9": (1.0, 2.0)}, "'kp9'"),
    ({"kp2": (5.0, 1.0)}, "kp2"),
    ({"kp2": (0.0, 1.0)}, "kp2"),
])
def test_bad_bounds_are_errors(bounds, match):
    with pytest.raises(ValueError, match=match):
        initial_gains("pd", bounds=bounds)


@pytest.mark.parametrize("targets", [
    {"joint1": [-1.0, -2.0]},
    {"joint1": [-1.0, -2.0], "joint2": [-1.0, -2.0, -3.0]},
    {"joint1": [-1.0, 2.0], "joint2": [-1.0, -2.0, -3.0, -4.0]},
    {"joint1": [-1.0, -2.0], "joint2": [-1.0, -2.0, -3.0 + 1j, -4.0]},
])
def test_bad_targets_are_errors(targets):
    with pytest.raises(ValueError, match="target poles"):
        initial_gains("c1", target_poles=targets)


def test_bad_gains_for_the_polynomials_are_errors():
    with pytest.raises(ValueError, match="kp9"):
        closed_loop_poles("pd", {"kp9": 1.0})


def test_main_prints_the_reports(capsys):
    from tuning.poles import main

    assert main(["c1", "c4", "--speed", "25"]) == 0
    out = capsys.readouterr().out
    assert "c1: stage-1 pole placement, speed 25" in out and "c4" in out and "not supported" in out
