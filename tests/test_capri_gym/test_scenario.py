"""``Scenario``: dotted-name construction, validation, the paper-trajectory rule, lane arrays."""

import json

import numpy as np
import pytest

from capri_gym import Scenario, rollout_batch
from capri_gym.artefacts import get_profile
from capri_gym.model import PlantParams
from capri_gym.sim import SimConfig
from capri_gym.trajectories import Trajectory2, make_reference, paper_trajectory

USER_TRAJ = """\
type: sines
name: slow_sines
p11d: [{amplitude: 0.2, omega: 2.0}]
p12d: [{amplitude: 0.3, omega: 3.0, phase: 0.5}]
"""


def test_defaults_are_the_paper_setting():
    s = Scenario()
    assert s.plant == PlantParams.default() and s.belief is None and s.belief_params == s.plant
    assert s.artefacts == get_profile("paper") and s.artefacts.saturation == (7.5, 7.5)
    assert s.sim == SimConfig() and s.trajectory == 1 and s.x0 == (0.0,) * 6
    r = s.resolved()
    assert r.sim.substeps == 2 and r.belief == s.plant and r.window == (10.0, 20.0)
    assert r.resolved() is r


def test_dotted_overrides_set_each_part(tmp_path):
    path = tmp_path / "user.yaml"
    path.write_text(USER_TRAJ)
    s = Scenario.from_overrides({"plant.k": 20, "artefacts.potentiometer.sigma": 2e-3,
                                 "sim.Ts": 5e-4, "trajectory": str(path), "belief.m2": 0.9,
                                 "x0": "offset", "window": (1.0, 2.0), "sim.T": 2.0})
    assert s.plant.k == 20 and s.belief.m2 == 0.9 and s.belief.k == 20  # belief starts from plant
    assert s.artefacts.potentiometer.sigma == 2e-3 and s.artefacts.potentiometer.enabled
    assert s.sim.Ts == 5e-4 and s.sim.T == 2.0 and s.x0 == (0.0, 0.4, 0.4, 0.0, 0.0, 0.0)
    assert s.reference.name == "slow_sines" and s.paper_trajectory is None
    assert s.samples.shape == (4001, 2, 5) and s.window == (1.0, 2.0)
    # whole fields first, then their dotted parameters; the original is unchanged
    t = s.replace(**{"artefacts.dac.bits": 10, "artefacts": "ideal"})
    assert t.artefacts.dac.bits == 10 and t.artefacts.dac.enabled and not t.artefacts.tachometers.enabled
    assert s.artefacts.dac.bits == 12
    assert Scenario().replace(**{"artefacts.saturation": None}).current_limits == (np.inf, np.inf)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"plantt": 1}, "unknown scenario field 'plantt'; allowed: plant, plant.<param>"),
    ({"plant.kk": 1}, "unknown scenario field 'plant.kk'; allowed: plant.m2"),
    ({"sim.dt": 1}, "unknown scenario field 'sim.dt'; allowed: sim.Ts"),
    ({"trajectory.amplitude": 1}, "unknown scenario field 'trajectory.amplitude'"),
    ({"plant.k": -1.0}, "scenario field plant.k: PlantParams.k must be > 0"),
    ({"artefacts.pot.sigmaa": 1}, "scenario field artefacts.pot.sigmaa: unknown parameter"),
    ({"sim.Ts": 0.0}, "scenario field sim.Ts: SimConfig.Ts must be finite and > 0"),
    ({"trajectory": "missing.yaml"}, "scenario field trajectory: unknown trajectory spec"),
    ({"x0": [1, 2]}, "scenario field x0: x0 must be 6 finite values"),
    ({"window": (5.0, 30.0)}, "scenario field window"),
    ({"plant": "chain99"}, "scenario field plant: unknown plant variant"),
    ({"artefacts": "nosuch"}, "scenario field artefacts: unknown artefact profile"),
    ({"artefacts.delay_s": 0.3e-3, "sim.substeps": 2}, "delay_s=0.0003 must be a multiple"),
])
def test_bad_fields_raise_one_line_naming_the_field(overrides, message):
    with pytest.raises(ValueError) as exc:
        Scenario.from_overrides(overrides)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_fields_lists_every_dotted_name_and_each_is_accepted():
    names = Scenario.fields()
    assert {"plant.k", "belief.k", "artefacts.potentiometer.sigma", "artefacts.saturation",
            "artefacts.friction.Fc", "sim.substeps", "trajectory", "x0", "window"} <= set(names)
    assert len(names) == len(set(names))


def test_paper_trajectory_is_one_rule():
    for spec, n in ((1, 1), (np.int64(2), 2), ("3", 3), (" 1 ", 1), (Trajectory2(**_t2()), 2),
                    (make_reference(3, period=4.0), 3), (4, None), (True, None), ("traj1", None),
                    ({"type": "sines", "p11d": [], "p12d": []}, None)):
        assert paper_trajectory(spec) == n, spec
    assert Scenario(trajectory="2").paper_trajectory == 2


def _t2():
    from capri_gym.trajectories import builtin_defaults

    return builtin_defaults(2)


def test_lane_inputs_run_the_same_lanes_as_rollout_batch():
    s = Scenario.from_overrides({"artefacts": "realistic", "sim.T": 0.5, "trajectory": 2})
    inp = s.lane_inputs("c3", "paper", [3, 4])
    assert inp.plants.shape[0] == 2 and not np.array_equal(inp.plants[0], inp.plants[1])  # mismatch
    assert inp.sim.substeps == 6 and inp.ref is s.samples and not inp.ref.flags.writeable
    res = inp.run()
    b = rollout_batch("c3", "paper", 2, [3, 4], T=0.5, artefacts="realistic")
    np.testing.assert_array_equal(res.err, b.result.err)
    np.testing.assert_array_equal(res.cmd, b.result.cmd)
    m = s.metrics(res.err, res.cmd, res.status, res.t_end)
    np.testing.assert_array_equal(m["err2"], b.metrics["err2"])


def test_lane_inputs_apply_the_belief_and_check_shapes():
    s = Scenario.from_overrides({"plant.k": 20.0})
    inp = s.lane_inputs("c2", "paper:1", 0)
    assert inp.controller.belief.k == 20.0  # believes the (nominal) true plant
    assert inp.options[0] == 20.0 / 0.25  # C2's kc from the belief
    with pytest.raises(ValueError, match="do not broadcast"):
        s.lane_inputs("pd", np.tile(Scenario().controller("pd").gains("paper", 1), (2, 1)), [0, 1, 2])
    with pytest.raises(ValueError, match=r"x0 must be a finite \(2, 6\)"):
        s.lane_inputs("pd", "paper", [0, 1], x0=np.zeros((3, 6)))


def test_describe_is_plain_data():
    d = Scenario.from_overrides({"artefacts.tach.clip": False}).describe()
    json.dumps(d)
    assert d["artefacts"] == "paper[tach.clip=False]" and d["sim"]["substeps"] == 2
    assert d["paper_trajectory"] == 1 and d["saturation"] == (7.5, 7.5) and d["window"] == [10.0, 20.0]


def test_one_scenario_from_dotted_overrides_gives_the_same_errors_in_env_rollout_and_tuner(tmp_path):
    """Issue 12's must-show: plant.k = 20, an artefact override and a user trajectory file."""
    import gymnasium as gym

    from capri_gym import ControllerPolicy
    from capri_gym.controllers import get_controller
    from capri_gym.rollout import run_scenario_one
    from tuning.evaluator import Setting

    path = tmp_path / "slow_sines.yaml"
    path.write_text(USER_TRAJ)
    s = Scenario.from_overrides({"plant.k": 20.0, "artefacts.potentiometer.sigma": 2e-3,
                                 "trajectory": str(path), "sim.T": 2.0})
    gains, seed = "paper:1", 5

    env = gym.make("capri_gym/CapriArm-v0", scenario=s)
    policy = ControllerPolicy("c3", gains, env=env)
    assert policy.controller.belief.k == 20.0
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        done = term or trunc
    assert not term
    by_env = (info["metrics"]["err1"], info["metrics"]["err2"])

    one = run_scenario_one(s, "c3", gains, seed)
    ctrl = s.controller("c3")
    tuner = Setting.create(ctrl, s).evaluate(ctrl.gains(gains, None)[None, :], np.array([seed]))
    assert by_env == (one.err1, one.err2) == (float(tuner["err1"][0]), float(tuner["err2"][0]))
    np.testing.assert_array_equal(env.unwrapped.lanes.cmd[0], one.ic)
    # the scenario mattered: the nominal plant and the default sigma give other errors
    nominal = run_scenario_one(s.replace(**{"plant.k": 50.0}), "c3", gains, seed)
    assert nominal.err2 != one.err2
    assert get_controller("c3").belief.k == 50.0


@pytest.mark.parametrize("core", ["scalar", "exact"])
def test_the_metrics_only_path_gives_the_same_metrics_in_bounded_memory(core, monkeypatch):
    """traces=False runs blocks of lanes and drops their traces: the metrics are those of one
    call with traces, bit for bit, and the traces held at a time stay within the block budget."""
    import sys
    import tracemalloc

    from capri_gym.controllers import get_controller
    from capri_gym.rollout import lanes_per_block, run_scenario

    s = Scenario(artefacts="paper", sim=SimConfig(T=4.0))
    budget = 2**20 * 8
    block = lanes_per_block(s.sim.n_steps, budget)  # at least one tile per thread
    n = 4 * block + 10  # several blocks, the last one partial, on any thread count
    rng = np.random.default_rng(3)
    gains = get_controller("pd").spec.paper_values(1) * rng.uniform(0.7, 1.3, (n, 4))
    seeds = np.arange(n) % 7
    whole = run_scenario(s, "pd", gains, seeds, core=core)
    per_lane = whole.result.err[0].nbytes + whole.result.cmd[0].nbytes
    monkeypatch.setattr(sys.modules["capri_gym.rollout"], "BLOCK_BYTES", budget)
    tracemalloc.start()
    only = run_scenario(s, "pd", gains, seeds, core=core, traces=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert only.result.err is None and only.result.cmd is None
    assert set(only.metrics) == set(whole.metrics)
    for k, v in whole.metrics.items():
        np.testing.assert_array_equal(only.metrics[k], v, err_msg=k)
    np.testing.assert_array_equal(only.result.status, whole.result.status)
    np.testing.assert_array_equal(only.result.t_end, whole.result.t_end)
    # one block's traces and its metrics' temporaries, not the whole batch's traces
    assert peak < 3 * block * per_lane < n * per_lane
    with pytest.raises(ValueError, match="record_full=True keeps the full traces"):
        run_scenario(s, "pd", gains[:2], seeds[:2], record_full=True, traces=False)
