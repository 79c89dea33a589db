"""The tuner's evaluator: a setting's kernel compiled ahead in another process, and when the
main job asks for it."""

from __future__ import annotations

import dataclasses

import pytest

from capri_gym import _numba_cache
from capri_gym.artefacts import get_profile
from capri_gym.scenario import Scenario
from capri_gym.sim import SimConfig
from tuning import tune
from tuning.config import TuneConfig
from tuning.evaluator import Setting


def _setting(core: str) -> Setting:
    scenario = Scenario(artefacts=get_profile("paper"), sim=SimConfig(T=20.0), trajectory=1)
    return Setting.create(scenario.controller("pd"), scenario, core)


def test_compile_ahead_runs_the_settings_kernel_in_another_process_and_reports_no_error():
    """The child gets the whole setting (pickled) and runs its kernel once; a setting it cannot
    run comes back as one line naming the error, not as a traceback or a hang."""
    assert _setting("exact").compile_ahead().wait() is None
    broken = dataclasses.replace(_setting("exact"), core="no-such-core")
    why = broken.compile_ahead().wait()
    assert why is not None and why.startswith("ValueError") and "no-such-core" in why and "\n" not in why


def test_the_report_core_compiles_ahead_only_on_a_cold_cache_and_another_core(monkeypatch):
    cfg = TuneConfig(core="fast")  # the main job's: search on fast, report on exact
    assert cfg.report_core == "exact"
    monkeypatch.setattr(_numba_cache, "is_cold", lambda core="scalar": False)
    assert tune._compile_report_core_ahead(_setting(cfg.core), cfg) is None
    cold: list[str] = []
    monkeypatch.setattr(_numba_cache, "is_cold", lambda core="scalar": cold.append(core) or True)
    same = cfg.replace(core="exact")
    assert tune._compile_report_core_ahead(_setting(same.core), same) is None
    ahead = tune._compile_report_core_ahead(_setting(cfg.core), cfg)
    assert ahead is not None and ahead.wait() is None
    assert cold == [cfg.report_core]


@pytest.mark.slow
def test_the_child_compiles_into_the_cache_this_process_reads(tmp_path, monkeypatch):
    """On an empty kernel cache the child's compile leaves the lane kernel's index in the
    cache folder a process of this environment reads (``CAPRI_GYM_NUMBA_CACHE``), before
    anything here has compiled it."""
    monkeypatch.setenv("CAPRI_GYM_NUMBA_CACHE", str(tmp_path))
    assert not list(tmp_path.rglob(_numba_cache.KERNEL_FILES["exact"]))
    assert _setting("exact").compile_ahead().wait() is None
    assert list(tmp_path.rglob(_numba_cache.KERNEL_FILES["exact"]))
