"""The controller registry: the paper's seven, and an eighth law added by this file alone.

The eighth law (PD on the motor angles with damping on the motor speeds, no velocity
reference) is written here and registered with one call; nothing else in the package knows
it, yet ``capri simulate``, ``tune`` and the env's ``ControllerPolicy`` run it.
"""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from capri_gym import ControllerPolicy, rollout
from capri_gym.cli import main
from capri_gym.controllers import (
    CONTROLLER_NAMES,
    controller_entry,
    controller_names,
    gain_spec,
    get_controller,
    laws,
    register_controller,
    reported_controllers,
    structure,
    unregister_controller,
)
from capri_gym.controllers.dispatch import evaluate_law, law_of
from capri_gym.controllers.laws import law
from capri_gym.env import ENV_ID

NAME = "pdm"


@law("kp1", "kp2", "kd1", "kd2")
@njit(nogil=True, inline="always")
def pdm_law(g, o, Pb, y, r):
    """PD on the motor angles p11, p22; damping on the motor speeds themselves."""
    nan = math.nan
    tau1 = -g[0] * (y[0] - r[0, 0]) - g[2] * y[3]
    tau2 = -g[1] * (y[2] - r[1, 0]) - g[3] * y[5]
    return tau1, tau2, nan, nan, nan, nan, nan, nan, nan


def _gain(unit, paper, bounds):
    return {"unit": unit, "torque": True, "paper": paper, "bounds": bounds, "log": True}


GAINS = {"table": "test: the PD gains of Table 3", "gains": {
    "kp1": _gain("N m/rad", [1500, 1500, 1500], [100, 20000]),
    "kp2": _gain("N m/rad", [250, 250, 250], [1, 4000]),
    "kd1": _gain("N m s/rad", [30, 30, 30], [0.3, 500]),
    "kd2": _gain("N m s/rad", [5, 5, 5], [0.2, 80]),
}}


@pytest.fixture(scope="module")
def eighth():
    entry = register_controller(NAME, pdm_law, GAINS, poles=structure.PD)
    yield entry
    unregister_controller(NAME)
    assert NAME not in controller_names()


def test_the_paper_controllers_are_the_registry_rows():
    assert controller_names()[:7] == CONTROLLER_NAMES == ("pd", "sli", "spb", "c1", "c2", "c3", "c4")
    assert reported_controllers() == ("pd", "sli", "spb", "c1", "c3", "c4")
    assert [controller_entry(n).cid for n in CONTROLLER_NAMES] == list(range(7))
    for name in CONTROLLER_NAMES:
        entry = controller_entry(name)
        assert entry.law.gain_names == gain_spec(name).names and entry.cacheable
    assert controller_entry("c2").options == ("kc",) and controller_entry("c3").poles is structure.C3


def test_a_law_whose_gain_names_disagree_with_its_specification_is_refused():
    pd_form = {"gains": dict(GAINS["gains"])}
    with pytest.raises(ValueError, match=r"its law reads gains \['lam1', 'lam2', 'kd11', 'kd22'\] but its "
                                         r"gain specification lists \['kp1', 'kp2', 'kd1', 'kd2'\]"):
        register_controller("bad", laws.sli_law, pd_form)
    with pytest.raises(ValueError, match="declares no gain names"):
        register_controller("bad", njit(lambda g, o, Pb, y, r: (0.0,) * laws.NSIG), pd_form)
    assert "bad" not in controller_names()


@pytest.mark.parametrize("name, message", [
    ("pd", "controller name 'pd' is taken"), ("all", "controller name 'all' is taken"),
    ("Mine", "must be a lower-case identifier"),
])
def test_registration_names_are_checked(name, message):
    with pytest.raises(ValueError, match=message):
        register_controller(name, pdm_law, GAINS)


def test_unknown_options_and_builtin_removal_are_refused():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['gain'\] of controller 'x'; allowed"):
        register_controller("x", pdm_law, GAINS, options=("gain",))
    with pytest.raises(ValueError, match="one of the paper's and cannot be removed"):
        unregister_controller("pd")


def test_compiled_callers_need_a_constant_controller_id():
    @njit
    def runtime_id(cid, g, o, Pb, y, r):
        return law_of(cid, g, o, Pb, y, r)

    pd = get_controller("pd")
    with pytest.raises(TypingError, match="compile-time constant"):
        runtime_id(pd.cid, np.ones(4), pd.options_array(), pd.belief_array(), np.zeros(6), np.zeros((2, 5)))


@pytest.mark.slow  # an eighth law recompiles the cores
def test_the_eighth_law_is_a_controller(eighth):
    ctrl = get_controller(NAME)
    assert NAME in controller_names() and ctrl.cid == eighth.cid >= 7 and not eighth.cacheable
    y, r = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0]), np.zeros((2, 5))
    g = ctrl.to_si(ctrl.gains("paper", 1))
    expected = [-g[0] * 0.1 - g[2] * 1.0, -g[1] * 0.3 - g[3] * 3.0]
    np.testing.assert_allclose(ctrl(0.0, y, r), expected, rtol=1e-15)
    assert evaluate_law(ctrl.cid, g, ctrl.options_array(), ctrl.belief_array(), y, r)[:2] == tuple(expected)
    with pytest.raises(ValueError, match=r"option kc applies to controller\(s\) c2, not pdm"):
        get_controller(NAME, kc=50.0)


@pytest.mark.slow  # an eighth law recompiles the cores
def test_capri_simulate_runs_it(eighth, capsys):
    assert main(["simulate", "--controller", NAME, "--traj", "1", "--T", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ref = rollout(NAME, traj=1, gains="paper", T=1.0, seed=0)
    assert out["controller"] == NAME and out["err2"] == ref.metrics["err2"] > 0


@pytest.mark.slow  # an eighth law recompiles the cores
def test_controller_policy_drives_the_env_like_the_rollout(eighth):
    env = gym.make(ENV_ID, trajectory=1, artefacts="paper", episode_length=1.0)
    policy = ControllerPolicy(NAME, "paper", env=env)
    obs, _ = env.reset(seed=3)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        done = term or trunc
    ref = rollout(NAME, traj=1, gains="paper", T=1.0, seed=3, artefacts="paper")
    np.testing.assert_array_equal(env.unwrapped.lanes.err[0][:, :2], ref.e)
    assert info["metrics"]["err2"] == ref.metrics["err2"]


@pytest.mark.slow  # an eighth law recompiles the cores
def test_tune_tunes_it_with_a_stage1_from_its_pole_structure(eighth, tmp_path):
    args = ["tune", "--controller", NAME, "--traj", "1", "--T", "1", "--seeds", "1", "--batch-size", "2",
            "--trials", "2", "--transfer", "1", "--no-plots", "--no-progress", "--core", "scalar",
            "--out", str(tmp_path)]  # the registry, not the lane core (a kernel compile per law)
    assert main(args) == 0
    (run,) = (tmp_path / NAME / "traj1").glob("*/best.json")
    best = json.loads(run.read_text())
    assert best["controller"] == NAME and set(best["gains"]) == {"kp1", "kp2", "kd1", "kd2"}
    stage1 = json.loads((run.parent / "config.json").read_text())["stage1"]
    assert stage1["supported"] and set(stage1["achieved_poles"]) == {"joint1", "joint2"}
