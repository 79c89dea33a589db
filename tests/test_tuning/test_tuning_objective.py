"""Objective, search space, storage URLs, settings and the sampler loops of ``tune``.

The sampler contract test runs every sampler's batch loop on a cheap synthetic evaluator
(no simulation), so it checks the loop itself: batches, trial counts, enqueued trials first.
"""

from __future__ import annotations

import numpy as np
import optuna
import pytest

from capri_gym.controllers import gain_spec
from tuning.config import TuneConfig
from tuning.engine import Budget, Job, derived_seed, prepare_study, run_job
from tuning.objective import Objective, ObjectiveConfig, aggregate, lane_costs
from tuning.space import SearchSpace, parse_bound
from tuning.storage import parse_storage


def _metrics(n: int, err2: float = 10.0, diverged=None, t_end=None) -> dict[str, np.ndarray]:
    m = {k: np.full(n, v) for k, v in dict(err1=1.0, err2=err2, ic_rms1=0.5, ic_rms2=0.4, chattering1=0.01,
                                            chattering2=0.02, hf_rms2=0.01, ic_peak2=1.0, sat_frac1=0.0,
                                            sat_frac2=0.01).items()}
    m["diverged"] = np.zeros(n, bool) if diverged is None else np.asarray(diverged)
    m["failed"] = m["diverged"].copy()
    m["t_end"] = np.full(n, 20.0) if t_end is None else np.asarray(t_end, float)
    for k in ("err1", "err2", "ic_rms1", "ic_rms2", "chattering1", "chattering2", "hf_rms2"):
        m[k] = np.where(m["diverged"], np.nan, m[k])
    return m


def test_lane_cost_is_the_weighted_sum_of_the_metrics():
    cfg = ObjectiveConfig(err1=2.0, err2=0.5, input=1.0, chattering=100.0, saturation=10.0)
    c = lane_costs(_metrics(3), 20.0, cfg)
    expected = 2.0 * 1.0 + 0.5 * 10.0 + (0.5 + 0.4) + 100.0 * (0.01 + 0.02) + 10.0 * 0.01
    np.testing.assert_allclose(c, expected)


def test_divergence_penalty_is_finite_deterministic_and_grows_the_earlier_it_diverged():
    cfg = ObjectiveConfig()
    m = _metrics(4, diverged=[False, True, True, True], t_end=[20.0, 19.0, 5.0, 0.1])
    c = lane_costs(m, 20.0, cfg)
    assert np.all(np.isfinite(c))
    assert c[0] < cfg.divergence < c[1] < c[2] < c[3] <= 2 * cfg.divergence
    np.testing.assert_array_equal(c, lane_costs(m, 20.0, cfg))
    # A completed but terrible lane never costs more than a diverged one.
    huge = lane_costs(_metrics(1, err2=1e9), 20.0, cfg)
    assert huge[0] == cfg.divergence < c[1]


def test_mean_and_cvar_aggregation():
    costs = np.array([[1.0, 2.0, 3.0, 10.0], [4.0, 4.0, 4.0, 4.0]])
    np.testing.assert_allclose(aggregate(costs, ObjectiveConfig()), [4.0, 4.0])
    for alpha, expected in ((0.25, [10.0, 4.0]), (0.5, [6.5, 4.0])):
        cvar = ObjectiveConfig(aggregation="cvar", cvar_alpha=alpha)
        np.testing.assert_allclose(aggregate(costs, cvar), expected)


@pytest.mark.parametrize("bad", [{"aggregation": "median"}, {"err2": -1.0}, {"cvar_alpha": 0.0},
                                 {"divergence": 0.0}, {"chatter": 1.0}])
def test_objective_config_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        ObjectiveConfig.from_mapping(bad)


class _Recorder:
    """A synthetic lane evaluator: cost = sum of squared log distance to a target."""

    def __init__(self, target: np.ndarray) -> None:
        self.target, self.calls = target, []

    def __call__(self, gains: np.ndarray, seeds: np.ndarray) -> dict[str, np.ndarray]:
        self.calls.append((gains.copy(), seeds.copy()))
        d = np.sum(np.log(gains / self.target) ** 2, axis=1) + 1e-3 * seeds
        m = _metrics(len(seeds))
        m["err2"] = d
        m["err1"] = np.zeros(len(seeds))
        return m


def test_objective_makes_one_call_with_every_trial_on_the_same_seeds():
    rec = _Recorder(np.array([1.0, 2.0]))
    obj = Objective(rec, (3, 5, 7), 20.0)
    res = obj(np.array([[1.0, 2.0], [2.0, 2.0]]))
    assert len(rec.calls) == 1
    gains, seeds = rec.calls[0]
    np.testing.assert_array_equal(seeds, [3, 5, 7, 3, 5, 7])
    np.testing.assert_array_equal(gains[:3], [[1.0, 2.0]] * 3)
    assert res.costs.shape == (2,) and res.costs[0] < res.costs[1]
    assert res.criteria[0]["lane_costs"] and len(res.criteria[0]["lane_costs"]) == 3
    assert {"err1", "err2", "chattering2", "sat_frac2", "n_diverged", "cost_err"} <= set(res.criteria[0])


def test_search_space_from_the_gain_spec_and_unit_cube_round_trip():
    spec = gain_spec("sli")
    space = SearchSpace.from_spec(spec, {"kd22": [0.5, 20]})
    assert space.names == spec.names and space.low[3] == 0.5 and space.high[3] == 20
    g = spec.paper_values(1)
    np.testing.assert_allclose(space.from_unit(space.to_unit(g)), g)
    d = space.distributions()
    assert all(d[n].log for n in space.names)
    with pytest.raises(ValueError, match=r"exclude the paper's gain kd22 = 6"):
        SearchSpace.from_spec(spec, {"kd22": [10, 20]}).check_contains(g, "the paper's gain")
    with pytest.raises(ValueError, match="unknown gain name"):
        SearchSpace.from_spec(spec, {"kp9": [1, 2]})
    assert parse_bound("kd22=0.5:20") == ("kd22", (0.5, 20.0))
    with pytest.raises(ValueError, match="NAME=LOW:HIGH"):
        parse_bound("kd22=3")


@pytest.mark.parametrize("url", ["sqlite:///tmp/x.db", "journal:///tmp/j.log",
                                 "postgresql+psycopg://u:pw@127.0.0.1:5432/db",
                                 "postgresql+psycopg://u@localhost/db"])
def test_valid_storage_urls(url):
    spec = parse_storage(url)
    assert spec.kind in ("sqlite", "journal", "postgresql")
    assert "pw" not in spec.redacted()


@pytest.mark.parametrize("url", ["nonsense", "sqlite://", "sqlite:///x.txt", "redis://h/0",
                                 "postgresql+psycopg://127.0.0.1/db", "postgresql+psycopg://u@h:99999/db",
                                 "postgresql+psycopg://u@h:5432/", "journal://"])
def test_malformed_storage_urls_name_the_value_and_the_allowed_forms(url):
    with pytest.raises(ValueError) as info:
        parse_storage(url)
    msg = str(info.value)
    assert repr(url) in msg and "postgresql+psycopg://" in msg and "sqlite:///" in msg


def test_tune_config_is_strict_and_the_run_id_ignores_the_budget():
    cfg = TuneConfig()
    with pytest.raises(ValueError, match="unknown tuning setting"):
        cfg.replace(trails=3)
    with pytest.raises(ValueError, match="unknown sampler"):
        cfg.replace(sampler="bayes")
    assert cfg.run_id("sli", 1) == cfg.replace(trials=3, workers=2).run_id("sli", 1)
    assert cfg.run_id("sli", 1) != cfg.replace(seeds=2).run_id("sli", 1)
    assert cfg.run_id("sli", 1) != cfg.run_id("sli", 2)
    assert cfg.seed_list == (0, 1, 2, 3)


def test_the_core_is_checked_and_only_fast_makes_a_study_of_its_own():
    cfg = TuneConfig()
    with pytest.raises(ValueError, match=r"core='simd'; allowed: scalar, exact, fast"):
        cfg.replace(core="simd")
    # the default config's study id is the one it had before the core was a setting
    assert cfg.run_id("sli", 1) == "tpe-1528a5f1"  # main at 4dcb883
    assert cfg.replace(core="exact").run_id("sli", 1) == cfg.run_id("sli", 1)  # the same bits
    assert cfg.replace(core="fast").run_id("sli", 1) != cfg.run_id("sli", 1)


def test_budget_split_adds_up_and_seeds_differ_per_worker_and_resume():
    shares = Budget(trials=11).split(3)
    assert [b.trials for b in shares] == [4, 4, 3]
    assert len({derived_seed(0, 0, 0), derived_seed(0, 0, 1), derived_seed(0, 16, 0)}) == 3
    assert derived_seed(5, 3, 1) == derived_seed(5, 3, 1)


@pytest.mark.parametrize("sampler", ["tpe", "cmaes", "random", "de"])
def test_sampler_contract_batches_counts_and_enqueued_trials_first(sampler, tmp_path):
    space = SearchSpace.from_spec(gain_spec("sli"))
    target = gain_spec("sli").paper_values(1) * np.array([1.3, 0.7, 1.1, 0.9])
    rec = _Recorder(target)
    obj = Objective(rec, (0, 1), 20.0, ObjectiveConfig(input=0, chattering=0, saturation=0))
    spec = parse_storage(f"sqlite:///{tmp_path / 's.db'}")
    job = Job(obj, space, spec, "contract", sampler, 0, batch_size=8, de=(2, "powell", 0.25))
    start = gain_spec("sli").paper_values(1)
    prepare_study(job.open(), "contract", space, [("paper:1", start), ("other", start * 1.5)])
    n = run_job(job, Budget(trials=24))
    study = optuna.load_study(study_name="contract", storage=job.open())
    done = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert n == len(done) and (18 <= n <= 24 if sampler == "de" else n == 24)
    assert [t.user_attrs["origin"] for t in done[:2]] == ["paper:1", "other"]
    first = rec.calls[0][0]  # the enqueued gains lead the first batched call (two seeds each)
    other = space.clip(start * 1.5)
    np.testing.assert_allclose(first[[0, 1, 2, 3]], [start, start, other, other])
    assert max(len(seeds) for _, seeds in rec.calls) == 2 * 8  # a batch of 8 trials in one call
    assert all("criteria" in t.user_attrs for t in done)
    assert study.best_value <= done[0].value


@pytest.mark.parametrize("sampler", ["tpe", "cmaes", "random"])
def test_sqlite_study_stores_every_evaluated_trial_once_in_order_across_a_resume(sampler, tmp_path):
    # on SQLite the loop samples from an in-memory mirror and adds each batch to the storage
    space = SearchSpace.from_spec(gain_spec("sli"))
    rec = _Recorder(gain_spec("sli").paper_values(1) * 1.2)
    obj = Objective(rec, (0, 1), 20.0, ObjectiveConfig(input=0, chattering=0, saturation=0))
    job = Job(obj, space, parse_storage(f"sqlite:///{tmp_path / 's.db'}"), "mirror", sampler, 0,
              batch_size=8)
    prepare_study(job.open(), "mirror", space, [("paper:1", gain_spec("sli").paper_values(1))])
    assert run_job(job, Budget(trials=20)) == 20
    assert run_job(job, Budget(trials=12)) == 12
    trials = optuna.load_study(study_name="mirror", storage=job.open()).get_trials()
    assert [t.number for t in trials] == list(range(32))
    assert all(t.state == optuna.trial.TrialState.COMPLETE and t.datetime_complete for t in trials)
    evaluated = np.concatenate([gains[::2] for gains, _ in rec.calls])  # two seeds per trial
    np.testing.assert_allclose([space.vector(t.params) for t in trials], evaluated)
    assert len({tuple(space.vector(t.params)) for t in trials[1:]}) == 31  # no trial stored twice


def test_a_resumed_cmaes_study_raises_no_deprecation_warning(tmp_path):
    """Issue 13 item 17: no CmaEsSampler(x0=...) (deprecated in Optuna 4.9); CMA-ES goes on
    from the state it stored, and its resumed trials stay inside the box."""
    import warnings

    space = SearchSpace.from_spec(gain_spec("sli"))
    rec = _Recorder(gain_spec("sli").paper_values(1) * 1.2)
    obj = Objective(rec, (0,), 20.0, ObjectiveConfig(input=0, chattering=0, saturation=0))
    job = Job(obj, space, parse_storage(f"sqlite:///{tmp_path / 's.db'}"), "cma", "cmaes", 0, batch_size=4)
    prepare_study(job.open(), "cma", space, [("paper:1", gain_spec("sli").paper_values(1))])
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        assert run_job(job, Budget(trials=9)) == 9
        assert run_job(job, Budget(trials=8)) == 8  # resumed: the best trial exists now
    trials = optuna.load_study(study_name="cma", storage=job.open()).get_trials()
    assert any(k.startswith("cma:") for k in trials[-1].system_attrs)
    assert all(np.all(space.low <= space.vector(t.params)) for t in trials)


def test_the_seed_cvar_is_the_packages_one_cvar():
    """CVaR over seeds goes through tuning.aggregation: alpha x S computed as 3.0000000000000004
    (0.3 x 10) takes the worst 3, not 4 (objective.py had its own ceil, without the tolerance)."""
    costs = np.arange(20.0).reshape(2, 10)
    cvar = ObjectiveConfig(aggregation="cvar", cvar_alpha=0.3)
    np.testing.assert_array_equal(aggregate(costs, cvar), [8.0, 18.0])


@pytest.mark.parametrize("s", [1, 2, 4, 7, 8, 9, 33])
def test_the_trials_seed_means_are_each_rows_filtered_mean_bit_for_bit(s):
    """The criteria's per-trial means, computed for every trial at once, equal the mean of each
    trial's finite lanes (None when there are none) on values over 16 decades with nan and inf."""
    from tuning.objective import _mean_or_none, _row_means

    rng = np.random.default_rng(s)
    n = 60
    x = rng.normal(size=n * s) * 10 ** rng.uniform(-8, 8, size=n * s)
    x[rng.random(n * s) < 0.05] = np.nan
    x[rng.random(n * s) < 0.02] = np.inf
    x[: s] = np.nan  # one trial with no finite lane
    want = [_mean_or_none(x[i * s:(i + 1) * s]) for i in range(n)]
    got = _row_means(x, n, s)
    assert got[0] is None
    assert [type(v) for v in got] == [type(v) for v in want]
    assert all(a is None and b is None or a == b for a, b in zip(got, want))
