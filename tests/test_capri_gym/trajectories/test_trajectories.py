"""Reference trajectories: one contract test over every implementation, plus oracle tests
against the figures of capri-model.md section 7 and section 12 item 7."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from capri_gym.config import config_dir
from capri_gym.trajectories import (
    Reference,
    Trajectory3,
    builtin_defaults,
    make_reference,
    wrap_callable,
)
from capri_gym.trajectories.builtin import (
    erlang_step_derivatives,
    sin_derivatives,
    theta_derivatives,
)

EXAMPLE = config_dir() / "trajectory_example.yaml"
SINES = {
    "type": "sines",
    "name": "test_sines",
    "p11d": [{"amplitude": 0.5, "omega": 3.0, "phase": 0.2}, {"amplitude": 0.1, "omega": 11.0}],
    "p12d": [{"amplitude": -0.3, "omega": 7.0, "phase": 1.0}],
    "offset": [0.1, -0.2],
}


def _five_order_callable(t):
    """A user callable returning only orders 0..4 (what the simulation needs)."""
    return make_reference(SINES)(t)[:, :5]


FACTORIES = {
    "traj1-literal": lambda: make_reference(1),
    "traj1-integral": lambda: make_reference(1, phase="integral"),
    "traj2-literal": lambda: make_reference("2"),
    "traj2-integral": lambda: make_reference(2, phase="integral", a=1.4),
    "traj3-n5": lambda: make_reference(3),
    "traj3-n1": lambda: make_reference(3, n=1),
    "traj3-offset": lambda: make_reference("3", square="offset", n=3, b=20.0),
    "sines-dict": lambda: make_reference(SINES),
    "sines-file": lambda: make_reference(EXAMPLE),
    "callable": lambda: make_reference(_five_order_callable),
}
SMOOTH = ["traj1-literal", "traj1-integral", "traj2-literal", "traj2-integral", "traj3-n5"]
SMOOTH += ["sines-dict"]


@pytest.fixture(params=list(FACTORIES), scope="module")
def ref(request) -> Reference:
    return FACTORIES[request.param]()


# ---- contract --------------------------------------------------------------------------
def test_contract_shapes(ref: Reference) -> None:
    assert isinstance(ref, Reference) and isinstance(ref.name, str)
    assert ref.orders >= 5
    assert ref(0.3).shape == (2, ref.orders)
    assert ref(np.linspace(0, 1, 7)).shape == (2, ref.orders, 7)
    assert ref(np.zeros((3, 4))).shape == (2, ref.orders, 3, 4)
    assert np.all(np.isfinite(ref(np.linspace(0.0, 20.0, 2001))))


def test_contract_sample(ref: Reference) -> None:
    T, Ts = 2.0, 1e-3
    samples = ref.sample(T, Ts)
    assert samples.shape == (2001, 2, 5)
    assert samples.dtype == np.float64 and samples.flags.c_contiguous
    t = np.arange(2001) * Ts
    np.testing.assert_array_equal(samples, np.moveaxis(ref(t)[:, :5], -1, 0))
    for k in (0, 1, 777, 2000):
        np.testing.assert_allclose(samples[k], ref(k * Ts)[:, :5], rtol=1e-13, atol=1e-13)
    assert ref.sample(0.0, Ts).shape == (1, 2, 5)


def test_contract_describe_and_passthrough(ref: Reference) -> None:
    desc = ref.describe()
    assert isinstance(desc, dict)
    json.dumps(desc)  # provenance must be serialisable, as JSON and as safe YAML
    yaml.safe_dump(desc)
    assert make_reference(ref) is ref
    if "trajectory" in desc:
        options = dict(desc)
        assert make_reference(options.pop("trajectory"), **options) == ref
    elif desc.get("type") == "sines":
        assert make_reference(desc) == ref


# ---- oracle: derivatives ---------------------------------------------------------------
def _switch_distance(t: np.ndarray, half: float) -> np.ndarray:
    return np.abs(t - half * np.round(t / half))


@pytest.mark.parametrize("key", SMOOTH)
def test_derivatives_match_central_differences(key: str) -> None:
    ref = FACTORIES[key]()
    h = 1e-5
    t = np.linspace(0.01, 12.0, 4001)
    if key.startswith("traj3"):
        t = t[_switch_distance(t, 2.5) > 1e-3]
    y, up, down = ref(t), ref(t + h), ref(t - h)
    for m in range(1, 6):
        numeric = (up[:, m - 1] - down[:, m - 1]) / (2 * h)
        scale = np.max(np.abs(y[:, m]), axis=-1, keepdims=True)
        assert np.max(np.abs(numeric - y[:, m]) / scale) < 1e-4, f"order {m}"


def test_faa_di_bruno_matches_section_7_formulas() -> None:
    rng = np.random.default_rng(0)
    th = rng.normal(size=(6, 50)) * [[3.0], [2.0], [5.0], [20.0], [100.0], [400.0]]
    s, c = np.sin(th[0]), np.cos(th[0])
    t1, t2, t3, t4, t5 = th[1:]
    expected = [
        s,
        c * t1,
        -s * t1**2 + c * t2,
        -c * t1**3 - 3 * s * t1 * t2 + c * t3,
        s * t1**4 - 6 * c * t1**2 * t2 - 3 * s * t2**2 - 4 * s * t1 * t3 + c * t4,
        c * t1**5
        + 10 * s * t1**3 * t2
        - 15 * c * t1 * t2**2
        - 10 * c * t1**2 * t3
        - 10 * s * t2 * t3
        - 5 * s * t1 * t4
        + c * t5,
    ]
    got = sin_derivatives(th)
    for m in range(6):
        np.testing.assert_allclose(got[m], expected[m], rtol=1e-12, atol=1e-12 * np.abs(expected[m]).max())


@pytest.mark.parametrize("key", ["traj1-literal", "traj1-integral", "traj2-literal", "traj3-n5"])
def test_starts_at_rest(key: str) -> None:
    ref = FACTORIES[key]()
    scale = np.max(np.abs(ref(np.linspace(0.0, 5.0, 5001))), axis=-1)
    at0 = np.abs(ref(0.0))
    assert np.all(at0[:, :5] <= 1e-12 * scale[:, :5])
    np.testing.assert_array_equal(ref(-0.5), 0.0)  # at rest before t = 0


@pytest.mark.parametrize("n", range(1, 9))
def test_erlang_step_right_derivatives_at_zero(n: int) -> None:
    b = 7.0
    d = erlang_step_derivatives(np.array([0.0]), n, b, n + 2)[:, 0]
    np.testing.assert_array_equal(d[:n], 0.0)  # C^(n-1) ...
    assert d[n] == pytest.approx(b**n, rel=1e-14)  # ... and the n-th derivative jumps by b^n


# ---- oracle: trajectory 3 --------------------------------------------------------------
def test_traj3_continuous_across_switches() -> None:
    ref = make_reference(3)
    t_j = 2.5 * np.arange(0, 8)
    eps = 1e-10
    jump = ref(t_j) - ref(t_j - eps)
    scale = np.max(np.abs(ref(np.linspace(0.0, 20.0, 20001))), axis=-1)
    assert np.all(np.max(np.abs(jump[:, :5]), axis=-1) / scale[:, :5] < 1e-6)
    assert np.max(np.abs(jump[1, 5])) > 1e6  # the 5th derivative does jump (n = 5)


def test_traj3_peaks() -> None:
    ref = make_reference(3)
    one_period = ref.sample(10.0, 1e-3)[5000:]  # [5, 10] s on the 1 ms control grid
    assert np.max(np.abs(one_period[:, 1, 4])) == pytest.approx(1.7155e5, rel=1e-3)
    fine = ref(np.linspace(5.0, 10.0, 50001))[1]
    assert np.max(np.abs(fine[1])) == pytest.approx(9.38, rel=1e-3)
    assert np.max(np.abs(fine[2])) == pytest.approx(130.0, rel=1e-3)


def test_traj3_first_order_filter_as_printed() -> None:
    ref = make_reference(3, n=1)
    b = builtin_defaults(3)["b"]
    jump = ref(2.5)[1, 1] - ref(2.5 - 1e-10)[1, 1]
    assert jump == pytest.approx(-b * 1.6, rel=1e-6)  # 48 rad/s, right derivative
    assert ref(0.0)[1, 1] == pytest.approx(b * 0.8)  # the first step, of 0.8


def test_traj3_offset_square() -> None:
    ref = make_reference(3, square="offset")
    assert ref(2.4999)[1, 0] == pytest.approx(0.8, abs=1e-9)
    assert ref(4.9999)[1, 0] == pytest.approx(0.0, abs=1e-9)
    assert isinstance(ref, Trajectory3) and ref.switches(5.0)[1] == (2.5, -0.8)


# ---- oracle: trajectories 1 and 2 ------------------------------------------------------
def test_traj1_literal_velocity_and_acceleration() -> None:
    t = np.linspace(0.0, 20.0, 200001)
    y = make_reference(1)(t)[1]
    steady = t >= 10.0
    assert np.max(np.abs(y[1])) == pytest.approx(7.99, rel=1e-3)
    assert np.max(np.abs(y[1, steady])) == pytest.approx(7.20, rel=1e-3)
    assert np.max(np.abs(y[2])) == pytest.approx(116.0, rel=2e-3)
    assert np.max(np.abs(y[2, steady])) == pytest.approx(64.8, rel=1e-3)


def test_integral_phase_lag_and_bounded_frequency() -> None:
    integral = make_reference(1, phase="integral")
    vel = integral(np.linspace(0.0, 20.0, 20001))[1, 1]
    assert np.max(np.abs(vel)) <= 0.8 * 9.0 + 1e-9  # instantaneous frequency never above omega
    t = np.array([20.0])
    lag = theta_derivatives(t, "literal", 14.0, 9.0, 6) - theta_derivatives(t, "integral", 14.0, 9.0, 6)
    assert lag[0, 0] == pytest.approx(9.0 * 25.0 / 12.0 / 14.0, rel=1e-12)  # 1.34 rad
    np.testing.assert_allclose(lag[1:, 0], 0.0, atol=1e-12)  # same frequency in steady state


def test_traj2_definition() -> None:
    t = np.linspace(0.0, 5.0, 101)
    one, two = make_reference(1), make_reference(2)
    np.testing.assert_allclose(two(t)[0, 0], one(t)[1, 0], atol=1e-15)  # p11d = 0.8 sin(theta)
    theta = np.arcsin(one(1.3)[1, 0] / 0.8)
    assert two(1.3)[1, 0] == pytest.approx(0.4 * math.sin(2 * theta))


def test_defaults_are_the_documented_choices() -> None:
    assert builtin_defaults(1) == {"phase": "literal", "a": 14.0, "omega": 9.0, "amplitude": 0.8}
    assert builtin_defaults("3") == {
        "square": "symmetric",
        "n": 5,
        "b": 30.0,
        "period": 5.0,
        "amplitude": 0.8,
    }


# ---- user definitions ------------------------------------------------------------------
def test_user_json_file_and_dict_agree(tmp_path) -> None:
    path = tmp_path / "traj.json"
    path.write_text(json.dumps(SINES))
    t = np.linspace(0.0, 3.0, 31)
    np.testing.assert_array_equal(make_reference(str(path))(t), make_reference(SINES)(t))


def test_user_sines_value() -> None:
    y = make_reference(SINES)(0.7)
    assert y[0, 0] == pytest.approx(0.1 + 0.5 * math.sin(3 * 0.7 + 0.2) + 0.1 * math.sin(7.7))
    assert y[1, 2] == pytest.approx(0.3 * 49.0 * math.sin(7 * 0.7 + 1.0))


def test_callable_orders_and_shape_check() -> None:
    ref = wrap_callable(_five_order_callable)
    assert ref.orders == 5 and ref.name == "_five_order_callable"
    with pytest.raises(ValueError, match=r"expected \(2, m, 2\)"):
        make_reference(lambda t: np.zeros((2, 4) + np.shape(t)))
    with pytest.raises(ValueError, match="expected"):
        make_reference(lambda t: np.zeros((2, 5, 3)))


# ---- bad input -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, options, match",
    [
        (1, {"n": 5}, r"unknown option\(s\) for trajectory 1 \['n'\]; allowed: .*'phase'"),
        (3, {"phase": "literal"}, r"\['phase'\]; allowed: .*'square'"),
        (1, {"phase": "chirp"}, r"phase='chirp' is not allowed; allowed: \['literal', 'integral'\]"),
        (1, {"a": float("nan")}, r"a=nan is not allowed: must be a finite real number > 0"),
        (2, {"a": -1.0}, r"a=-1.0 is not allowed"),
        (1, {"omega": float("inf")}, r"omega=inf is not allowed"),
        (1, {"amplitude": "big"}, r"amplitude='big' is not allowed"),
        (3, {"n": 0}, r"n=0 is not allowed: must be an integer >= 1"),
        (3, {"n": 2.5}, r"n=2.5 is not allowed"),
        (3, {"b": 0.0}, r"b=0.0 is not allowed"),
        (3, {"square": "triangle"}, r"square='triangle' is not allowed; allowed: \['symmetric'"),
        (4, {}, r"unknown trajectory spec 4; allowed: 1, 2, 3"),
        ("4", {}, r"unknown trajectory spec '4'.*allowed: 1, 2, 3"),
        (1.5, {}, r"unknown trajectory spec 1.5; allowed: 1, 2, 3"),
        (None, {}, r"allowed: 1, 2, 3"),
        (True, {}, r"allowed: 1, 2, 3"),
        ("missing.yaml", {}, r"not an existing file\); allowed: 1, 2, 3"),
        (SINES, {"a": 1.0}, r"apply to the built-in trajectories"),
        ({"p12d": []}, {}, r"type=None is not allowed; allowed: \['sines'\]"),
        ({"type": "sines", "p13d": []}, {}, r"\['p13d'\]; allowed"),
        ({"type": "sines", "p12d": [{"amplitude": 1.0}]}, {}, r"needs 'amplitude' .* 'omega'"),
        ({"type": "sines", "p12d": [{"amplitude": 1, "omega": 1, "freq": 2}]}, {}, r"freq"),
        ({"type": "sines", "offset": [0.0]}, {}, r"offset=\(0.0,\) is not allowed"),
        ({"type": "sines"}, {}, r"sines trajectory 'sines' has no terms in p11d or p12d"),  # issue 13
        ({"type": "sines", "p11d": [], "offset": [0.1, 0.2]}, {}, r"has no terms"),
    ],
)
def test_bad_input_raises(spec, options, match) -> None:
    with pytest.raises(ValueError, match=match):
        make_reference(spec, **options)


def test_bad_times() -> None:
    ref = make_reference(1)
    with pytest.raises(ValueError, match="finite"):
        ref(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="Ts=0.0 is not allowed"):
        ref.sample(1.0, 0.0)
    with pytest.raises(ValueError, match="T=-1.0 is not allowed"):
        ref.sample(-1.0, 1e-3)


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(["a", "omega", "amplitude"]),
    value=st.sampled_from([float("nan"), float("inf"), -float("inf"), "1", None, True]),
)
def test_non_numbers_rejected(name: str, value) -> None:
    with pytest.raises(ValueError, match=f"{name}="):
        make_reference(1, **{name: value})
