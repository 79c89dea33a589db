"""The period profile (capri_gym.bench.period_profile): every stage measured in the scalar core
and in both trig modes of the lane form, and the lane loops are vector code. No timing claims."""

import math

import llvmlite.binding as llvm
import pytest

from capri_gym.bench import period_profile as pp

LEVELS = (1, 7)  # the plant alone and the whole period: each row compiles a loop (about 20 s)
STAGES = tuple(pp.STAGES[v - 1] for v in LEVELS)


@pytest.fixture(scope="module")
def row():
    return pp.profile("pd", T=0.05, repeats=1, levels=LEVELS)


@pytest.mark.slow  # the profile's kernels: 84 s to set up cold
def test_every_asked_stage_is_measured_in_every_core(row):
    assert tuple(row["ns_per_period"]) == STAGES
    assert set(row["ns_per_lane_period"]) == set(pp.TRIG_MODES)
    for trig in pp.TRIG_MODES:
        assert tuple(row["ns_per_lane_period"][trig]) == STAGES
    values = list(row["ns_per_period"].values())
    values += [v for trig in pp.TRIG_MODES for v in row["ns_per_lane_period"][trig].values()]
    assert len(values) == 3 * len(STAGES)
    assert all(math.isfinite(v) and v > 0 for v in values), values
    assert row["lanes"] == pp.TILE and row["lane_seeds"] == list(range(pp.TILE))
    table = pp.format_markdown([row]).splitlines()
    for stage in STAGES:  # one table row per stage: name, three cores, the ratio
        [line] = [ln for ln in table if ln.startswith(f"| {stage} |")]
        assert line.count("|") == 6 and line.count("(+") + line.count("(-") == 3, line


def test_bad_levels_are_refused_naming_the_range():
    with pytest.raises(ValueError, match=r"levels must be stage numbers 1 .. 8, got \(0, 9\)"):
        pp.profile("pd", T=0.05, repeats=1, levels=(0, 9))


@pytest.mark.skipif(not llvm.get_host_cpu_features().get("avx2", False),
                    reason="the vector-code check is for AVX2 (or AVX-512) hosts")
@pytest.mark.slow  # the profile's kernels: 84 s to set up cold
def test_the_lane_plant_loop_is_vector_code(row):
    # packed double multiplies on ymm (AVX2, 4 lanes) or zmm (AVX-512, 8 lanes: LLVM's choice
    # on an AVX-512 host such as Zen 4); the RK4 of 16 lanes would otherwise be scalar vmulsd
    counts = row["vector_counts"]
    for trig in pp.TRIG_MODES:
        c = counts[trig][pp.STAGES[0]]
        assert c["vmulpd_ymm"] + c["vmulpd_zmm"] > 50, (trig, c)
    # exact: libm's sincos widened to a vector intrinsic (then split per lane); fast: no call
    assert counts["exact"][pp.STAGES[0]]["vector_libm"] > 0
    assert counts["fast"][pp.STAGES[0]]["vector_libm"] == 0
