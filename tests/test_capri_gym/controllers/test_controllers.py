"""One contract test over the seven controllers, the [CHOICE] options, C4's rigid limit, bad input."""

import json

import numpy as np
import pytest
from _nominal import rollout, rollout_batch

from capri_gym import get_controller
from capri_gym.controllers import CONTROLLER_NAMES
from capri_gym.controllers.laws import O_C4_BASE_P12, O_KC, O_RIGID_J22, O_SPB_POS
from capri_gym.model import PlantParams
from capri_gym.rollout import OFFSET_X0
from capri_gym.sim import open_loop
from capri_gym.trajectories import make_reference

ALL = list(CONTROLLER_NAMES)
LYAPUNOV = ("c1", "c2", "c3", "c4")
USER_TRAJ = {"type": "sines", "p11d": [{"amplitude": 0.2, "omega": 2.0}],
             "p12d": [{"amplitude": 0.1, "omega": 3.0}]}



@pytest.fixture(params=ALL)
def ctrl(request):
    return get_controller(request.param)


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 6)) * [1, 1, 1, 5, 5, 5]
    r = make_reference(1)(rng.uniform(0.0, 20.0, n))[:, :5]  # (2, 5, n)
    return x, np.ascontiguousarray(np.moveaxis(r, -1, 0))


# ---- the contract --------------------------------------------------------------------------------
def test_gain_spec_is_valid_and_bounds_contain_the_paper_values(ctrl):
    spec = ctrl.spec
    assert spec.controller == ctrl.name and len(spec.names) == len(set(spec.names)) == spec.size >= 4
    assert set(spec.units) <= {"1/s", "N m/rad", "N m s/rad"}
    assert list(spec.torque_mask) == [u != "1/s" for u in spec.units]
    assert spec.log_scale.dtype == bool and np.all(0 < spec.lower) and np.all(spec.lower < spec.upper)
    for traj in (1, 2, 3):
        v = spec.paper_values(traj)
        assert np.all(spec.lower <= v) and np.all(v <= spec.upper), (traj, v)
    assert all(g.doc for g in spec.gains)


def test_gain_vector_round_trip(ctrl, tmp_path):
    spec = ctrl.spec
    for traj in (1, 2, 3):
        v = ctrl.gains("paper", traj)
        np.testing.assert_array_equal(ctrl.gains(f"paper:{traj}", traj=None), v)
        np.testing.assert_array_equal(ctrl.gains(spec.as_dict(v)), v)
        np.testing.assert_array_equal(ctrl.gains(list(v)), v)
        path = tmp_path / f"{ctrl.name}_{traj}.json"
        path.write_text(json.dumps({"controller": ctrl.name, "gains": spec.as_dict(v), "note": "tuned"}))
        np.testing.assert_array_equal(ctrl.gains(path), v)
        np.testing.assert_array_equal(ctrl.gains(str(path)), v)
        np.testing.assert_array_equal(ctrl.bind(str(path)).bound, v)
        scale = np.where(spec.torque_mask, 0.25, 1.0)
        np.testing.assert_array_equal(ctrl.to_si(v), v * scale)
        np.testing.assert_array_equal(ctrl.to_si(np.array([v, 2 * v])), [v * scale, 2 * v * scale])
    half = ctrl.replace(gain_scale=0.5)
    np.testing.assert_array_equal(half.to_si(v), v * np.where(spec.torque_mask, 0.5, 1.0))


def test_batched_lanes_equal_single_runs_bit_for_bit_and_are_deterministic(ctrl):
    v = ctrl.gains("paper", 1)
    G = np.array([v, 1.05 * v, 0.95 * v])
    kw = {"traj": 1, "T": 1.0, "x0": "offset", "record_full": True}
    batch = rollout_batch(ctrl, G, seeds=[0, 1, 2], **kw)
    for i in range(3):
        one = rollout_batch(ctrl, G[i], seeds=[i], **kw)
        np.testing.assert_array_equal(one.result.full[0], batch.result.full[i])
        np.testing.assert_array_equal(one.result.cmd[0], batch.result.cmd[i])
        assert one.metrics["err2"][0] == batch.metrics["err2"][i] or ctrl.name == "c2"
    again = rollout_batch(ctrl, G, seeds=[0, 1, 2], **kw)
    np.testing.assert_array_equal(again.result.full, batch.result.full)
    if ctrl.name != "c2":  # C2 diverges at 1 ms whatever its gains (section 11)
        traces = batch.result.full[:, :-1]  # the last sample has no torque
        assert not batch.diverged.any() and np.all(np.isfinite(traces[:, :, :16]))
        assert np.all(np.isfinite(traces[:, :, 16])) == (ctrl.name in LYAPUNOV)


def test_python_policy_is_the_law_of_the_compiled_core(ctrl):
    """The policy called from Python and stepped with open_loop reproduces the core exactly."""
    n, plant = 150, PlantParams.default()
    run = rollout(ctrl, traj=1, T=n * 1e-3, x0="offset", saturation=None)
    ref = make_reference(1).sample(n * 1e-3, 1e-3)
    policy = ctrl.bind("paper", 1)
    scale, x = plant.torque_per_amp * 2.4, OFFSET_X0.copy()
    steps = n if not run.diverged else int(round(run.t_diverged / 1e-3)) - 1  # C2: 24 ms
    assert steps > 20
    for k in range(steps):
        tau = policy(k * 1e-3, x, ref[k])
        np.testing.assert_array_equal(tau, run.tau_cmd[k])
        sig = policy.signals(k * 1e-3, x, ref[k])
        assert [sig["tau1"], sig["tau2"]] == tau.tolist()
        np.testing.assert_array_equal(sig["V"], run.V[k])
        applied = plant.torque_per_amp * ((tau / scale) * 2.4)  # the actuator's arithmetic, no limit
        x = open_loop(plant, x, applied[None, :], substeps=run.provenance["substeps"])[1]
        np.testing.assert_array_equal(x, run.x[k + 1])
    # a Reference object works as well as its sampled block
    np.testing.assert_array_equal(policy(0.5, x, make_reference(1)), policy(0.5, x, make_reference(1)(0.5)))


def test_finite_output_and_V_where_defined(ctrl):
    X, R = _random_states(40)
    for x, r in zip(X, R):
        sig = ctrl.signals(0.0, x, r)
        assert np.isfinite(sig["tau1"]) and np.isfinite(sig["tau2"])
        assert np.isfinite(sig["V"]) == (ctrl.name in LYAPUNOV)
        if ctrl.name in LYAPUNOV:
            assert sig["V"] >= 0.0


# ---- paper gains, options ----------------------------------------------------------------------
def test_c2_defaults_to_c3s_gains():
    c2, c3 = get_controller("c2"), get_controller("c3")
    assert c2.spec.names == c3.spec.names
    for traj in (1, 2, 3):
        np.testing.assert_array_equal(c2.gains("paper", traj), c3.gains("paper", traj))


def test_paper_values_are_tables_3_to_8():
    assert get_controller("pd").spec.as_dict(get_controller("pd").gains("paper", 2)) == {
        "kp1": 1500, "kp2": 10, "kd1": 4, "kd2": 3.5}
    np.testing.assert_array_equal(get_controller("c4").gains("paper", 2), [48, 40, 12, 1.4, 8])
    np.testing.assert_array_equal(get_controller("c1").gains("paper", 3), [25, 25, 34, 2.8, 24, 10])


def test_every_choice_is_an_option_that_reaches_the_law():
    X, R = _random_states(5, seed=3)
    pairs = [
        ("c2", {"kc": 50.0}, O_KC, 200.0, 50.0),
        ("spb", {"spb_correction": "position"}, O_SPB_POS, 0.0, 1.0),
        ("c4", {"c4_base": "p12"}, O_C4_BASE_P12, 0.0, 1.0),
        ("sli", {"rigid_joint2": "d22"}, O_RIGID_J22, 1.0, 0.0),
        ("spb", {"rigid_joint2": "d22"}, O_RIGID_J22, 1.0, 0.0),
    ]
    for name, option, slot, default, changed in pairs:
        base, alt = get_controller(name), get_controller(name, **option)
        assert base.options_array()[slot] == pytest.approx(default)
        assert alt.options_array()[slot] == changed
        assert not np.allclose(base(0.0, X[0], R[0]), alt(0.0, X[0], R[0])), (name, option)
    assert get_controller("c2").kc_value == pytest.approx(200.0)  # k / gain_scale
    assert get_controller("c2", gain_scale=0.5).kc_value == pytest.approx(100.0)


def test_c4_with_base_p12_diverges_and_spb_position_correction_is_unstable():
    assert rollout("c4", x0="offset", T=2.0, saturation=None, c4_base="p12").diverged
    assert not rollout("c4", x0="offset", T=2.0, saturation=None).diverged
    spb = rollout("spb", T=5.0, saturation=None, spb_correction="position")
    assert spb.diverged or spb.rms_e12 > 0.1


def test_belief_is_the_controllers_own():
    heavy = PlantParams.default().replace(J22=0.03)
    x, r = _random_states(1)
    a, b = get_controller("c4"), get_controller("c4", belief=heavy)
    assert not np.allclose(a(0.0, x[0], r[0]), b(0.0, x[0], r[0]))
    assert b.describe()["belief"].endswith("+replace")


# ---- controller 4 tends to rigid Slotine-Li (8.8) ------------------------------------------------
def _rigid_slotine_li(params, g, x, r):
    """Rigid SL on the link variables, joint-2 inertia d22 + J22, damping kd22 + kd33."""
    lam1, lam2, kd11, kd22, kd33 = g
    lam, K = np.array([lam1, lam2]), np.diag([kd11, kd22 + kd33])
    q, v = x[:2], x[3:5]
    e, de = q - r[:, 0], v - r[:, 1]
    qr1, qr2, s = r[:, 1] - lam * e, r[:, 2] - lam * de, de + lam * e
    c, sn = params.h * np.cos(q[1] - q[0]), params.h * np.sin(q[1] - q[0])
    D = np.array([[params.d11, c], [c, params.d22 + params.J22]])
    C = np.array([[0.0, -sn * v[1]], [sn * v[0], 0.0]])
    return D @ qr2 + C @ qr1 - K @ s


def test_c4_tends_to_rigid_slotine_li_as_k_grows():
    X, R = _random_states(20, seed=5)
    X[:, 2], X[:, 5] = X[:, 1], X[:, 4]  # on the rigid manifold p22 = p12
    gaps = []
    for k in (1e3, 1e5, 1e7):
        plant = PlantParams.default().replace(k=k)
        c4 = get_controller("c4", belief=plant)
        g = c4.to_si(c4.gains("paper", 1))
        gap = max(np.abs(c4(0.0, x, r) - _rigid_slotine_li(plant, g, x, r)).max() for x, r in zip(X, R))
        scale = max(np.abs(_rigid_slotine_li(plant, g, x, r)).max() for x, r in zip(X, R))
        gaps.append(gap / scale)
    assert gaps[2] < 1e-5
    assert gaps[1] < 0.03 * gaps[0] and gaps[2] < 0.03 * gaps[1]  # O(1/k)


# ---- bad input ------------------------------------------------------------------------------------
def test_unknown_controller_lists_the_seven():
    with pytest.raises(ValueError, match="unknown controller 'c5'") as info:
        get_controller("c5")
    assert all(name in str(info.value) for name in ALL)
    with pytest.raises(ValueError, match="pd, sli, spb, c1, c2, c3, c4"):
        rollout("lqr")


@pytest.mark.parametrize(("gains", "match"), [
    ([48, 14.6, 12, 1.2], "takes 5 gains"),
    ([48, 14.6, 12, 1.2, float("nan")], "gain kd33 .* must be finite"),
    ([48, 14.6, float("inf"), 1.2, 6.6], "gain kd11 .* must be finite"),
    ([48, 14.6, 12, 1.2, 1e6], r"gain kd33 = 1e\+06 .* outside its bounds \[0.3, 150\]"),
    ([0.01, 14.6, 12, 1.2, 6.6], r"gain lam1 = 0.01 .* outside its bounds \[2, 1000\]"),
    ({"lam1": 48}, "missing gain"),
    ({"lam1": 48, "lam2": 1, "kd11": 1, "kd22": 1, "kd33": 1, "kp": 3}, "unknown gain name"),
    ("paper:4", "expected 'paper'"),
    ("no_such_file.json", "not 'paper', 'paper:N' or an existing JSON file"),
    ([[1, 2], [3, 4]], r"shape \(5,\)"),
])
def test_bad_gains_are_named(gains, match):
    with pytest.raises(ValueError, match=match):
        get_controller("c4").gains(gains)


def test_gains_files_are_checked(tmp_path):
    c4 = get_controller("c4")
    other = tmp_path / "c3.json"
    other.write_text(json.dumps({"controller": "c3", "gains": list(get_controller("c3").gains())}))
    with pytest.raises(ValueError, match="for controller 'c3', not 'c4'"):
        c4.gains(other)
    scaled = tmp_path / "scaled.json"
    scaled.write_text(json.dumps({"controller": "c4", "gains": list(c4.gains()), "gain_scale": 1.0}))
    with pytest.raises(ValueError, match="gain_scale=1.0"):
        c4.gains(scaled)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        c4.gains(broken)
    (tmp_path / "empty.json").write_text(json.dumps({"controller": "c4"}))
    with pytest.raises(ValueError, match="needs a 'gains' entry"):
        c4.gains(tmp_path / "empty.json")


def test_bad_options_and_rollout_arguments():
    with pytest.raises(ValueError, match="option kc applies to controller"):
        get_controller("c4", kc=50.0)
    with pytest.raises(ValueError, match="unknown option 'lam'"):
        get_controller("c4", lam=3)
    with pytest.raises(ValueError, match="allowed: \\['velocity', 'position'\\]"):
        get_controller("spb", spb_correction="speed")
    with pytest.raises(ValueError, match="gain_scale must be"):
        get_controller("pd", gain_scale=0.0)
    with pytest.raises(ValueError, match="kc must be"):
        get_controller("c2", kc=-1.0)
    with pytest.raises(ValueError, match="paper:1"):
        rollout("c4", traj=USER_TRAJ, T=1.0)
    assert not rollout("c4", traj=USER_TRAJ, gains="paper:1", T=1.0).diverged
    with pytest.raises(ValueError, match="x0="):
        rollout("pd", x0="far", T=1.0)
    with pytest.raises(ValueError, match="x0 must be"):
        rollout("pd", x0=[0, 1], T=1.0)
    with pytest.raises(ValueError, match="do not broadcast"):
        rollout_batch("pd", np.tile(get_controller("pd").gains(), (3, 1)), seeds=[0, 1], T=1.0)
    with pytest.raises(ValueError, match="measurement must have shape"):
        get_controller("pd")(0.0, [0, 0], make_reference(1))


def test_mismatch_changes_the_true_plant_per_seed_and_friction_enters_the_plant():
    """The true plant of lane i is artefacts.true_plant(plant, seed_i); the belief stays nominal."""
    from capri_gym.artefacts import ArtefactConfig, Mismatch
    from capri_gym.model import Friction

    mismatch = ArtefactConfig(mismatch=Mismatch(spread=0.1))
    b = rollout_batch("c4", "paper", seeds=[3, 3, 4], T=1.0, artefacts=mismatch, record_full=True)
    full = b.result.full
    np.testing.assert_array_equal(full[0], full[1])
    assert not np.array_equal(full[0], full[2])
    plant = mismatch.true_plant(PlantParams.default(), 4)
    by_hand = rollout_batch("c4", "paper", seeds=[4], T=1.0, plant=plant, record_full=True)
    np.testing.assert_array_equal(by_hand.result.full[0], full[2])  # same plant, nominal belief
    friction = rollout("c4", T=1.0, artefacts=ArtefactConfig(friction=Friction()))
    assert not np.array_equal(friction.x, rollout("c4", T=1.0).x)
    assert rollout("c4", artefacts="realistic", T=2.0).rms_e12 < 0.05
