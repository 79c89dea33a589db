"""Checks 1-5 of capri-model.md section 12: the plant model and its parameters."""

import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from capri_gym.model import (
    PlantParams,
    accelerations,
    coriolis_matrix,
    energy,
    flexible_mode,
    inertia_matrix,
    inverse_dynamics,
    reflected_inertias,
)
from capri_gym.model.dynamics import HAS_SINCOS, cos_sin
from capri_gym.sim import open_loop

angles = st.floats(-10, 10, allow_nan=False)
speeds = st.floats(-50, 50, allow_nan=False)


def test_default_parameters_match_the_spec(plant):
    assert plant.J11 == pytest.approx(0.014763, abs=5e-7)
    assert plant.J22 == pytest.approx(0.014765, abs=5e-7)
    assert plant.h == pytest.approx(0.017568, rel=1e-12)
    assert plant.M11 == pytest.approx(0.0221822, rel=1e-9)
    assert plant.d11 == pytest.approx(0.0369452, rel=1e-6)
    assert plant.d22 == pytest.approx(0.020836, rel=1e-9)
    assert plant.N == pytest.approx(25.0)
    assert plant.torque_per_amp * 2.4 == pytest.approx(7.5)


@pytest.mark.parametrize(
    "name, j11, j22, w0, w90",
    [
        ("chain25", 0.014763, 0.014765, 85.98, 76.07),
        ("two_rotors", 0.014063, 0.005315, 116.04, 108.66),
        ("chain50a", 0.056013, 0.056015, 62.07, 57.38),
        ("chain50b", 0.059052, 0.059054, 61.49, 56.98),
    ],
)
def test_variants_table_of_section_4(name, j11, j22, w0, w90):
    p = PlantParams.variant(name)
    assert p.J11 == pytest.approx(j11, abs=5e-7)
    assert p.J22 == pytest.approx(j22, abs=5e-7)
    assert flexible_mode(p, 0.0) == pytest.approx(w0, abs=0.006)
    assert flexible_mode(p, math.pi / 2) == pytest.approx(w90, abs=0.006)


def test_overrides_recompute_chain_inertias_unless_given():
    p = PlantParams.variant("chain25", rho1=0.2)
    assert p.J11 == pytest.approx(PlantParams.variant("chain50a").J11)
    q = PlantParams.variant("chain25", rho1=0.2, J22=0.02)
    assert q.J22 == 0.02
    assert PlantParams.variant("chain25", k=5.0).k == 5.0
    assert reflected_inertias(21e-6, 21e-6, 7e-6, 1e-6, 1.77e-6, 1.36e-6, 2e-6, 0.4, 0.1)[1] == (
        pytest.approx(0.014765, abs=5e-7)
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"k": 0.0}, "k must be > 0"),
        ({"I2": -1e-3}, "I2 must be > 0"),
        ({"J22": 0.0}, "J22 must be > 0"),
        ({"m2": float("nan")}, "m2 must be finite"),
        ({"rho1": 2.0}, r"rho1 must be in \(0, 1\]"),
        ({"stiffness": 1.0}, "unknown plant parameter.*allowed"),
    ],
)
def test_bad_parameters_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlantParams.variant("chain25", **kwargs)


def test_unknown_variant_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="chain25.*chain50a.*chain50b.*two_rotors"):
        PlantParams.variant("chain100")


def test_shapes_are_checked_not_broadcast(plant):
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 6\)"):
        accelerations(plant, np.zeros(5), np.zeros(2))
    with pytest.raises(ValueError, match="leading shape"):
        accelerations(plant, np.zeros((3, 6)), np.zeros((1, 2)))
    assert accelerations(plant, np.zeros((4, 3, 6)), np.zeros((4, 3, 2))).shape == (4, 3, 3)
    assert energy(plant, np.zeros((2, 6))).shape == (2,)


@settings(max_examples=200, deadline=None)
@given(angles, angles, speeds, speeds)
def test_check1_dD_minus_2C_is_skew_symmetric(p11, p12, v11, v12):
    plant = PlantParams.default()
    p1, v1 = np.array([p11, p12]), np.array([v11, v12])
    phi = p12 - p11
    dD = np.array([[0.0, -1.0], [-1.0, 0.0]]) * plant.h * math.sin(phi) * (v12 - v11)
    N = dD - 2.0 * coriolis_matrix(plant, p1, v1)
    assert np.max(np.abs(N + N.T)) < 1e-12


def _lagrangian_D(plant, q, complex_ok=True):
    """Inertia matrix of the link coordinates from the centre-of-mass kinetic energy."""
    p11, p12 = q

    def T(v11, v12):
        vg = plant.l1 * v11 * np.array([-np.sin(p11), np.cos(p11)]) + plant.a2 * v12 * np.array(
            [-np.sin(p12), np.cos(p12)]
        )
        return 0.5 * (plant.I1 + plant.J11) * v11**2 + 0.5 * plant.m2 * (vg @ vg) + 0.5 * plant.I2 * v12**2

    D = np.empty((2, 2), dtype=complex if complex_ok else float)
    D[0, 0] = 2 * T(1.0, 0.0)
    D[1, 1] = 2 * T(0.0, 1.0)
    D[0, 1] = D[1, 0] = T(1.0, 1.0) - T(1.0, 0.0) - T(0.0, 1.0)
    return D


@pytest.mark.parametrize("seed", range(5))
def test_check2_D_and_C_from_the_lagrangian(plant, seed):
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
    D = _lagrangian_D(plant, q.astype(complex)).real
    assert np.max(np.abs(D - inertia_matrix(plant, q))) < 1e-14
    # Christoffel symbols with complex-step derivatives of the Lagrangian D.
    dD = np.empty((2, 2, 2))
    for i in range(2):
        qc = q.astype(complex)
        qc[i] += 1e-30j
        dD[i] = _lagrangian_D(plant, qc).imag / 1e-30
    C = np.zeros((2, 2))
    for k in range(2):
        for j in range(2):
            C[k, j] = sum(0.5 * (dD[i, k, j] + dD[j, k, i] - dD[k, i, j]) * v[i] for i in range(2))
    assert np.max(np.abs(C - coriolis_matrix(plant, q, v))) < 1e-14


X0 = np.array([0.3, -0.5, -0.2, 2.0, -3.0, 5.0])


def test_check3_energy_conserved_with_zero_input(plant):
    E0 = energy(plant, X0)
    assert E0 == pytest.approx(2.528776, abs=1e-6)
    taus = np.zeros((20000, 2))
    fine = energy(plant, open_loop(plant, X0, taus, substeps=10))
    coarse = energy(plant, open_loop(plant, X0, taus, substeps=1))
    assert np.max(np.abs(fine - E0)) / E0 < 1e-8
    assert np.max(np.abs(coarse - E0)) / E0 < 1e-3


@pytest.mark.parametrize("seed", range(3))
def test_check4_work_energy_balance_over_a_held_period(plant, seed):
    rng = np.random.default_rng(seed)
    x = X0 + rng.normal(0, 0.3, 6)
    tau = rng.uniform(-5, 5, 2)
    xs = open_loop(plant, x, tau[None, :], substeps=10)
    dE = energy(plant, xs[1]) - energy(plant, xs[0])
    W = tau[0] * (xs[1, 0] - xs[0, 0]) + tau[1] * (xs[1, 2] - xs[0, 2])
    assert abs(dE - W) / energy(plant, xs[0]) < 1e-9


@pytest.mark.parametrize("phi0, expected", [(0.0, 85.977), (math.pi / 2, 76.066)])
def test_check5_flexible_mode_equals_the_linearisation(plant, phi0, expected):
    D = inertia_matrix(plant, np.array([0.0, phi0]))
    M = np.zeros((3, 3))
    M[:2, :2], M[2, 2] = D, plant.J22
    K = plant.k * np.array([[0, 0, 0], [0, 1, -1], [0, -1, 1]], dtype=float)
    lam = np.sort(np.abs(np.linalg.eigvals(np.linalg.solve(M, K))))
    assert lam[0] < 1e-9 and lam[1] < 1e-9
    assert math.sqrt(lam[2]) == pytest.approx(flexible_mode(plant, phi0), rel=1e-10)
    assert flexible_mode(plant, phi0) == pytest.approx(expected, abs=5e-4)
    # The same linearisation read off the compiled accelerations (central differences).
    J = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(6)
        dx[j] = 1e-7
        x0 = np.array([0.0, phi0, phi0, 0, 0, 0])
        tau = np.zeros(2)
        J[:, j] = (accelerations(plant, x0 + dx, tau) - accelerations(plant, x0 - dx, tau)) / 2e-7
    omega = np.sqrt(np.max(np.abs(np.linalg.eigvals(-J))))
    assert omega == pytest.approx(flexible_mode(plant, phi0), rel=1e-6)


def test_check5_free_oscillation_frequency(plant):
    x0 = np.array([0, 0, 1e-4, 0, 0, 0], dtype=float)
    xs = open_loop(plant, x0, np.zeros((2000, 2)), substeps=10)
    d = xs[:, 1] - xs[:, 2]  # spring deflection oscillates at the flexible mode
    t = np.arange(len(d)) * 1e-3
    up = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0]
    crossings = t[up] - d[up] * 1e-3 / (d[up + 1] - d[up])  # linear interpolation
    omega = 2 * math.pi * (len(crossings) - 1) / (crossings[-1] - crossings[0])
    assert omega == pytest.approx(85.977, rel=1e-3)


def test_inverse_dynamics_reproduces_the_forward_model(plant):
    """Feed-forward torques along a smooth motion drive the forward model along that motion."""
    t = np.linspace(0, 2, 2001)
    w = np.array([3.0, 5.0])
    amp = np.array([0.7, -0.5])
    p1d = np.stack([amp[i] * np.stack([np.sin(w[i] * t), w[i] * np.cos(w[i] * t),
                                       -w[i] ** 2 * np.sin(w[i] * t), -w[i] ** 3 * np.cos(w[i] * t),
                                       w[i] ** 4 * np.sin(w[i] * t)]) for i in range(2)])
    out = inverse_dynamics(plant, p1d)
    x = np.stack([p1d[0, 0], p1d[1, 0], out["p22"][0], p1d[0, 1], p1d[1, 1], out["p22"][1]], axis=-1)
    acc = accelerations(plant, x, out["tau"].T)
    assert np.max(np.abs(acc[:, 0] - p1d[0, 2])) < 1e-9
    assert np.max(np.abs(acc[:, 1] - p1d[1, 2])) < 1e-9
    assert np.max(np.abs(acc[:, 2] - out["p22"][2])) < 1e-8
    # p22 derivatives are consistent with p22 itself.
    assert np.max(np.abs(np.gradient(out["p22"][0], t)[5:-5] - out["p22"][1][5:-5])) < 1e-4


@njit
def _cos_sin_many(x, out):
    for i in range(x.shape[0]):
        out[i, 0], out[i, 1] = cos_sin(x[i])


def test_compiled_cos_sin_has_the_bits_of_math_cos_and_math_sin():
    # the core calls libm's sincos where there is one (glibc: HAS_SINCOS); it must not change
    # a single result
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-20.0, 20.0, 500_000),
                        rng.uniform(-1.0, 1.0, 500_000) * 10.0 ** rng.uniform(-12, 3, 500_000),
                        [0.0, -0.0, math.pi / 2, math.pi, 1e-300, 1e5]])
    out = np.empty((x.size, 2))
    _cos_sin_many(x, out)
    expected = np.array([(math.cos(v), math.sin(v)) for v in x])
    assert np.array_equal(out, expected)
    if sys.platform.startswith("linux"):
        assert HAS_SINCOS  # the compiled path above was libm's sincos, not the fallback
