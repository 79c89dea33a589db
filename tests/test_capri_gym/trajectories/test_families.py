"""Trajectory families: reproducible, prefix-stable, at rest at t = 0, inside the envelope."""

from __future__ import annotations

import numpy as np
import pytest

from capri_gym.feasibility import feasibility
from capri_gym.trajectories import validate_reference
from capri_gym.trajectories.families import (
    FilteredSteps,
    WindowedSines,
    family_defaults,
    make_family,
    parse_family_spec,
)

SHORT = {"duration": 6.0}  # a shorter feasibility horizon keeps the tests quick


@pytest.mark.parametrize("name", ["sines", "steps"])
def test_same_seed_same_members_and_prefix_stable(name: str) -> None:
    family = make_family(name, **SHORT)
    first = family.sample(3, 3)
    again = make_family(name, **SHORT).sample(3, 2)
    assert [r.describe() for r in again] == [r.describe() for r in first[:2]]
    assert family.member(3, 2).describe() == first[2].describe()
    assert first[0].describe() != first[1].describe()
    assert family.sample(4, 1)[0].describe() != first[0].describe()
    t = np.linspace(0.0, 6.0, 301)
    np.testing.assert_array_equal(first[1](t), family.member(3, 1)(t))


@pytest.mark.parametrize("name", ["sines", "steps"])
def test_generator_draws_are_reproducible(name: str) -> None:
    family = make_family(name, **SHORT)
    a = family.sample(np.random.default_rng(11), 2)
    b = family.sample(np.random.default_rng(11), 2)
    assert [r.describe() for r in a] == [r.describe() for r in b]
    origin = a[1].describe()["origin"]
    assert family.member(origin["seed"], origin["index"]).describe() == a[1].describe()


@pytest.mark.parametrize("name", ["sines", "steps"])
def test_members_are_references_at_rest_and_feasible(name: str) -> None:
    family = make_family(name, **SHORT)
    for ref in family.sample(0, 2):
        validate_reference(ref)
        np.testing.assert_allclose(ref(0.0)[:, :4], 0.0, atol=1e-12)  # position .. jerk
        np.testing.assert_array_equal(ref(-1.0), 0.0)
        f = feasibility(family.plant, ref, T=family.duration)
        assert max(p / s for p, s in zip(f.peak, family.saturation)) <= family.torque_margin


@pytest.mark.parametrize("name", ["sines", "steps"])
def test_derivatives_match_finite_differences(name: str) -> None:
    ref = make_family(name, **SHORT).member(0, 0)
    t, h = np.linspace(0.3, 5.7, 40) + 1e-4, 1e-6  # away from the switching instants
    fd = (ref(t + h) - ref(t - h)) / (2 * h)
    scale = np.abs(ref(t)).max(axis=(0, 2), keepdims=True)[:, 1:]
    np.testing.assert_allclose(fd[:, :-1] / scale, ref(t)[:, 1:] / scale, atol=1e-5)


def test_sines_stay_in_the_paper_envelope() -> None:
    family = make_family("sines", **SHORT)
    for ref in family.sample(1, 4):
        assert isinstance(ref, WindowedSines)
        for terms in ref.terms:
            amp = np.abs([a for a, _, _ in terms])
            omega = np.array([w for _, w, _ in terms])
            assert family.terms[0] <= len(terms) <= family.terms[1]
            assert np.all((omega >= family.omega[0]) & (omega <= family.omega[1]))
            assert amp.sum() <= family.amplitude[1] + 1e-12
            assert amp @ omega <= family.max_velocity + 1e-9
            assert amp @ omega**2 <= family.max_acceleration + 1e-9


def test_steps_hold_random_levels_after_the_filter() -> None:
    family = make_family("steps", **SHORT)
    ref = family.member(2, 0)
    assert isinstance(ref, FilteredSteps)
    assert ref.switches[0] == 0.0 and ref.switches[-1] < family.duration
    gaps = np.diff(ref.switches)
    assert np.all((gaps >= family.dwell[0]) & (gaps <= family.dwell[1]))
    settled = ref(np.array(ref.switches[1:]) - 1e-9)[:, 0]  # just before the next switch
    np.testing.assert_allclose(settled, np.array(ref.levels)[:, :-1], atol=2e-3)
    coupled = make_family("steps", coupled=True, **SHORT).member(2, 0)
    np.testing.assert_array_equal(coupled.levels[0], -np.array(coupled.levels[1]))


def test_bad_names_and_options_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown trajectory family 'waves'; allowed: \['sines', 'steps'\]"):
        make_family("waves")
    with pytest.raises(ValueError, match=r"unknown option\(s\) of family 'sines' \['period'\]"):
        make_family("sines", period=2.0)
    with pytest.raises(ValueError, match=r"omega=\[5.0, 1.0\] is not allowed"):
        make_family("sines", omega=[5.0, 1.0])
    with pytest.raises(ValueError, match="torque_margin=1.5 is not allowed"):
        make_family("steps", torque_margin=1.5)
    with pytest.raises(ValueError, match="n=-1 is not allowed"):
        make_family("sines").sample(0, -1)
    with pytest.raises(ValueError, match="no feasible member"):
        make_family("steps", saturation=[0.01, 0.01], max_tries=2, **SHORT).member(0, 0)
    assert parse_family_spec("family:sines") == "sines" and parse_family_spec("1") is None
    with pytest.raises(ValueError, match="allowed: family:sines, family:steps"):
        parse_family_spec("family:noise")
    assert set(family_defaults("sines")) >= {"omega", "amplitude", "ramp", "torque_margin"}
