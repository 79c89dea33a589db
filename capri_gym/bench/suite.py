"""``capri bench``: how fast the simulation runs, measured side by side in one process.

Every row runs the same closed loop (Capri plant, a paper controller with its trajectory-1
gains, the default artefacts ``paper``, trajectory 1, 1 ms period):

1. ``naive``: what a user writes first. ``scipy.integrate.solve_ivp`` over every 1 ms hold,
   the law and the sensor stages as plain Python: the package's own kernels run
   interpreted (``NUMBA_DISABLE_JIT=1``, in a subprocess), so the arithmetic is the same;
2. ``env``: the Gymnasium env through ``gymnasium.make``, stepped from Python by
   :class:`capri_gym.ControllerPolicy`;
3. ``single``: one compiled episode (one lane of :func:`capri_gym.sim.run_batch`);
4. ``batch N``: the batched evaluator at N lanes, both cores;
5. ``CartPole-v1`` stepping through ``gymnasium.make``, the ecosystem's yardstick.

Times are medians over repeats after a warm-up; ratios are taken within this run (the
machines are shared and noisy). The naive baseline runs a shorter episode and is scaled to
20 s (its cost per period is constant); the table says so.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.controllers import reported_controllers

__all__ = ["run_bench", "format_markdown", "naive_episode"]

CONTROLLERS = ("sli", "c4")
TARGETS = {
    "single_episode_speedup_vs_naive": 1000.0,
    "batched_episodes_per_s": {"sli": 1000.0, "c4": 300.0},
    "lane_fast_episodes_per_s": {"sli": 1000.0, "c4": 500.0},
    "lane_exact_vs_scalar": 2.0,
    "env_step_vs_cartpole": 1.0,
    "env_reset_us": 10.0,
    "env_step_with_resets_vs_cartpole": 1.0,
    "cold_compile_s": 15.0,
    "cached_start_s": 2.0,
    "tune_gain_vectors_per_s": 500.0,
    "substeps_max_abs_e12_rad": 1e-6,
}


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


# ---- 1. the naive baseline ------------------------------------------------------------------------
def naive_episode(controller: str, T: float, seed: int = 0) -> dict[str, float]:
    """One closed-loop run the way a first script does it (call with NUMBA_DISABLE_JIT=1).

    Each 1 ms hold is integrated by ``solve_ivp`` (RK45, rtol 1e-8) with the plant's
    right-hand side as a Python function; measurement, law and actuator are the package's
    kernels, which run as plain Python when numba's JIT is disabled.
    """
    from scipy.integrate import solve_ivp

    from capri_gym.artefacts.config import streams
    from capri_gym.sim import kernels as kn

    lanes = _batch_inputs(controller, 1, T)
    ctrl, P, A, Ts, ref = lanes.controller, lanes.plants[0], lanes.artefacts, lanes.sim.Ts, lanes.ref
    g, o, Pb = lanes.gains_si[0], lanes.options, lanes.beliefs
    n = lanes.sim.n_steps
    pot, tach, _ = streams(seed)
    xi = np.zeros((n + 1, kn.NXI))
    kn.draw_noise(A[kn.A_POT_ON] != 0.0, A[kn.A_TACH_ON] != 0.0, pot, tach, xi, 0, n + 1)
    S = np.zeros(kn.NS)
    kn.reset_state(S)
    x = np.zeros(6)
    t0 = time.perf_counter()
    e12 = []
    for k in range(n):
        y = kn.measure(A, S, tuple(x), xi, k, Ts)
        tau1, tau2, _ = kn.law_of(ctrl.cid, g, o, Pb, np.array(y), ref[k])
        u1, u2 = kn.command_from_torque(A, tau1, tau2)
        ta1, ta2 = kn.actuate(A, u1, u2)

        def rhs(_t: float, s: np.ndarray, ta1: float = ta1, ta2: float = ta2) -> np.ndarray:
            return np.array(kn.rhs(P, *s, ta1, ta2))

        sol = solve_ivp(rhs, (0.0, Ts), x, rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
        e12.append(x[1] - ref[k + 1, 1, 0])
    return {"seconds": time.perf_counter() - t0, "T": T, "max_abs_e12": float(np.max(np.abs(e12)))}


def _naive_subprocess(controller: str, T: float) -> dict[str, float]:
    code = (
        "import json, sys; from capri_gym.bench import naive_episode; "
        f"print(json.dumps(naive_episode({controller!r}, {T!r})))"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parent.parent)
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---- 2.-4. compiled paths --------------------------------------------------------------------------
def _batch_inputs(controller: str, n: int, T: float, profile: str = "paper",
                  n_seeds: int | None = None) -> Any:
    """The lane arrays of ``n`` lanes of the bench's scenario (trajectory 1, paper gains), with
    seeds 0 .. n-1, or 0 .. n_seeds-1 repeated (the tuner's common random numbers)."""
    from capri_gym import Scenario
    from capri_gym.sim import SimConfig

    seeds = np.arange(n) % (n_seeds or n)
    return Scenario(artefacts=profile, sim=SimConfig(T=T)).lane_inputs(controller, "paper", seeds)


def _run(inputs: Any, core: str = "scalar") -> Any:
    return inputs.run(core=core)


VARIANTS = (("scalar", "pcg64"), ("exact", "pcg64"), ("fast", "pcg64"), ("exact", "philox"),
            ("fast", "philox"))
"""(core, noise) of the side-by-side rows: the three cores on the default PCG64 noise, then
the lane cores on the counter-based noise (:mod:`capri_gym.artefacts.philox`)."""
SHARED_SEEDS = 8
"""The tuner's common random numbers in the side-by-side rows: seeds 0-7 repeated."""


def variant_name(core: str, noise: str) -> str:
    """``core`` on the default noise, ``core+noise`` on another."""
    return core if noise == "pcg64" else f"{core}+{noise}"


VARIANT_NAMES = tuple(variant_name(*v) for v in VARIANTS)
"""The keys of :func:`cores_side_by_side`'s rows for :data:`VARIANTS`."""


def cores_side_by_side(controller: str, n: int, T: float, repeats: int,
                       profile: str = "paper", n_seeds: int | None = None,
                       variants: Sequence[tuple[str, str]] = VARIANTS) -> dict[str, Any]:
    """Episodes/s of every (core, noise) of ``variants`` on the same ``n`` lanes of ``T`` s
    (seeds as :func:`_batch_inputs`), interleaved in each repeat; medians, and the ratio to
    the first (the scalar core), keyed by :func:`variant_name`."""
    inputs = _batch_inputs(controller, n, T, profile, n_seeds)
    small = _batch_inputs(controller, 16, 0.1, profile)
    for core, noise in variants:
        small.run(core=core, noise=noise)  # compile / load
    names = [variant_name(*v) for v in variants]
    times: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(repeats):
        for name, (core, noise) in zip(names, variants):
            t0 = time.perf_counter()
            inputs.run(core=core, noise=noise)
            times[name].append(time.perf_counter() - t0)
    out: dict[str, Any] = {"lanes": n, "seeds": n_seeds or n}
    for name in names:
        wall = statistics.median(times[name])
        out[name] = {"wall_s": wall, "episodes_per_s": n / (wall * 20.0 / T),
                     "ns_per_lane_period": wall / (n * round(T * 1000)) * 1e9}
    for name in names:
        out[name]["vs_scalar"] = out[names[0]]["wall_s"] / out[name]["wall_s"]
    return out


def _metrics_only(controller: str, n: int, T: float, core: str) -> dict[str, Any]:
    """Peak traced memory (tracemalloc) and episodes/s of ``n`` lanes on the metrics-only path
    (``run_scenario(traces=False)``), seeds 0 .. n-1, trajectory 1, paper gains and artefacts."""
    from capri_gym import Scenario
    from capri_gym.rollout import lanes_per_block, run_scenario
    from capri_gym.sim import SimConfig

    scenario = Scenario(artefacts="paper", sim=SimConfig(T=T))
    run_scenario(scenario.replace(sim=SimConfig(T=0.1)), controller, "paper", np.arange(16), core=core,
                 traces=False)  # load the kernel first: its loading is not the path's memory
    tracemalloc.start()
    t0 = time.perf_counter()
    out = run_scenario(scenario, controller, "paper", np.arange(n), core=core, traces=False)
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    failed = int(np.count_nonzero(out.metrics["failed"]))
    return {"lanes": n, "T": T, "core": core, "peak_mb": peak / 2**20, "wall_s": wall,
            "episodes_per_s": n / (wall * 20.0 / T), "block": lanes_per_block(scenario.sim.n_steps),
            "failed": failed}


def _env_episode(controller: str, T: float, seed: int = 0) -> dict[str, Any]:
    import gymnasium as gym

    from capri_gym import ControllerPolicy

    env = gym.make("capri_gym/CapriArm-v0", trajectory=1, artefacts="paper", episode_length=T)
    policy = ControllerPolicy(controller, "paper:1", env=env)
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    steps, done, info = 0, False, {}
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    return {"seconds": time.perf_counter() - t0, "steps": steps, "metrics": info.get("metrics", {})}


def _identity(controller: str, T: float) -> dict[str, Any]:
    """err1/err2 of seed 0 from the env, a single compiled episode and lane 0 of a batch."""
    from capri_gym import rollout, rollout_batch

    env = _env_episode(controller, T)["metrics"]
    single = rollout(controller, traj=1, gains="paper:1", T=T, seed=0, artefacts="paper")
    batch = rollout_batch(controller, "paper:1", 1, np.arange(4), T=T, artefacts="paper").metrics
    values = {
        "env": (env["err1"], env["err2"]),
        "single": (single.err1, single.err2),
        "batch_lane0": (float(batch["err1"][0]), float(batch["err2"][0])),
    }
    return {"values": values, "identical": len(set(values.values())) == 1}


def _compile_times() -> dict[str, float]:
    """First-call time of a batched run in fresh processes: empty cache, then warm cache; and
    the same for one lane-vector kernel of each trig mode (C4, paper artefacts)."""
    code = (
        "import time; t0 = time.perf_counter(); import capri_gym; t1 = time.perf_counter(); "
        "capri_gym.rollout_batch('c4', 'paper', 1, [0], T=0.01); t2 = time.perf_counter(); "
        "import gymnasium as gym; e = gym.make('capri_gym/CapriArm-v0', episode_length=0.01); "
        "e.reset(seed=0); e.step(e.action_space.sample()); t3 = time.perf_counter(); "
        "capri_gym.rollout_batch('c4', 'paper', 1, [0], T=0.01, core='exact'); t4 = time.perf_counter(); "
        "capri_gym.rollout_batch('c4', 'paper', 1, [0], T=0.01, core='fast'); t5 = time.perf_counter(); "
        "print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "CAPRI_GYM_NUMBA_CACHE": cache}
        runs = []
        for _ in range(2):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True, cwd=Path(__file__).resolve().parent.parent)
            runs.append([float(v) for v in out.stdout.split()[-5:]])
    (imp0, core0, env0, exact0, fast0), (imp1, core1, env1, exact1, fast1) = runs
    return {"import_s": imp1, "cold_compile_s": core0 + env0, "cold_core_s": core0, "cold_env_s": env0,
            "cached_start_s": imp1 + core1 + env1, "cold_tile_exact_s": exact0, "cold_tile_fast_s": fast0,
            "cached_tile_exact_s": exact1, "cached_tile_fast_s": fast1}


TUNE_ROWS = {"scalar": ("scalar", "sqlite"), "fast": ("fast", "sqlite"), "fast+journal": ("fast", "journal")}
"""The bench's tune rows: core and study storage (exact gives the scalar core's bits and study)."""

TUNE_RESTARTS = 4
"""Restarts of the bench's tune row: the engine's default (configs/tuning.yaml)."""


def _tune_rate(trials: int, core: str = "scalar", storage: str = "sqlite") -> dict[str, Any]:
    """Gain vectors per second of ``tune --controller sli --traj 1 --sampler cma --restarts 4
    --seeds 1 --core CORE`` (``trials`` per restart), and where the study phase's time goes.

    ``vectors_per_s`` counts the study phase (first trial start to last trial end over the
    restarts' studies, from the study storage); ``command_vectors_per_s`` the whole command
    (stage 1, held-out re-evaluation on the exact core, transfer, plots). Side by side on the
    same gain vectors in the engine's rounds (4 restarts x 16 trials per call), on the same
    core: ``eval_s`` the evaluator alone (:meth:`tuning.evaluator.Setting.evaluate`: the core
    and the metrics), ``sim_s`` the core alone (no metrics). ``bookkeeping_s`` is the rest of
    the study phase: the samplers' ask and tell, the objective's criteria, the study writes.
    ``storage``: ``sqlite`` (the default run's study.db) or ``journal`` (``--storage
    journal:///...``, Optuna's append-only file: a trial's write is one line, not an ORM
    transaction).
    """
    import optuna

    from capri_gym import Scenario
    from capri_gym.cli import main
    from capri_gym.rollout import run_scenario
    from capri_gym.sim import SimConfig

    with tempfile.TemporaryDirectory() as out:
        argv = ["tune", "--controller", "sli", "--traj", "1", "--sampler", "cma", "--seeds", "1",
                "--restarts", str(TUNE_RESTARTS), "--trials", str(trials), "--core", core,
                "--no-progress", "--out", out]
        if storage == "journal":
            argv += ["--storage", f"journal:///{out}/study.log"]
        t0 = time.perf_counter()
        code = main(argv)
        wall = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f"tune exited with {code}")
        if storage == "sqlite":
            opened = optuna.storages.RDBStorage(f"sqlite:///{next(Path(out).rglob('study.db'))}")
        else:
            from optuna.storages.journal import JournalFileBackend

            opened = optuna.storages.JournalStorage(JournalFileBackend(f"{out}/study.log"))
        done = [t for name in optuna.get_all_study_names(opened)
                for t in optuna.load_study(study_name=name, storage=opened).get_trials(deepcopy=False)]
        span = (max(t.datetime_complete for t in done) - min(t.datetime_start for t in done))
    scenario = Scenario(artefacts="paper", sim=SimConfig(T=20.0), trajectory=1)
    controller = scenario.controller("sli")
    gains = np.array([[t.params[k] for k in controller.spec.names] for t in done])
    rounds = [gains[b:b + 16 * TUNE_RESTARTS] for b in range(0, len(gains), 16 * TUNE_RESTARTS)]
    t0 = time.perf_counter()
    for block in rounds:  # what the tuner's evaluator calls (tuning.evaluator.Setting.evaluate)
        run_scenario(scenario, controller, block, np.zeros(len(block), dtype=np.int64), check_bounds=False,
                     core=core, traces=False)
    eval_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for block in rounds:
        scenario.lane_inputs(controller, block, np.zeros(len(block), dtype=np.int64), None,
                             False).run(False, core, "pcg64")
    sim_s = time.perf_counter() - t0
    study_s = max(span.total_seconds(), 1e-9)
    n = len(done)
    return {"core": core, "storage": storage, "trials": n, "restarts": TUNE_RESTARTS, "wall_s": wall,
            "study_s": study_s,
            "vectors_per_s": n / study_s, "command_vectors_per_s": n / wall,
            "eval_s": eval_s, "eval_vectors_per_s": n / eval_s,
            "sim_s": sim_s, "sim_vectors_per_s": n / sim_s,
            "metrics_s": max(eval_s - sim_s, 0.0), "bookkeeping_s": max(study_s - eval_s, 0.0)}


def _substeps_fidelity(controllers: Sequence[str], trajs: Sequence[int]) -> dict[str, float]:
    """max |e12| between the default substeps and 10, ideal sensors, 20 s."""
    from capri_gym import rollout
    from capri_gym.sim import SimConfig

    out = {}
    for c in controllers:
        for traj in trajs:
            a = rollout(c, traj=traj, artefacts="ideal")
            b = rollout(c, traj=traj, artefacts="ideal", sim=SimConfig(substeps=10))
            n = min(len(a.e), len(b.e))
            out[f"{c}/traj{traj}"] = float(np.nanmax(np.abs(a.e[:n, 1] - b.e[:n, 1])))
    return out


# ---- the whole benchmark -----------------------------------------------------------------------------
def run_bench(quick: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Measure every row; returns a JSON-ready dict (see module docstring)."""
    import capri_gym  # noqa: F401  (registers the env, configures the numba cache)
    from capri_gym.bench.env_step import env_step_benchmark

    T = 2.0 if quick else 20.0
    naive_T = 0.1 if quick else 1.0
    repeats = 3 if quick else 5
    lanes = (1, 16, 64) if quick else (1, 16, 256, 4096)
    res: dict[str, Any] = {"quick": quick, "T": T, "naive_T": naive_T, "repeats": repeats,
                           "lanes": list(lanes), "controllers": {}}
    for c in CONTROLLERS:
        row: dict[str, Any] = {}
        log(f"[{c}] naive baseline ({naive_T} s episode, interpreted kernels, solve_ivp per hold)")
        naive = _naive_subprocess(c, naive_T)
        row["naive_episode_s"] = naive["seconds"] * 20.0 / naive_T
        _run(_batch_inputs(c, 2, 0.1))  # compile / load
        log(f"[{c}] single compiled episode")
        single = _batch_inputs(c, 1, T)
        row["single_episode_s"] = _median_time(lambda single=single: _run(single), repeats) * 20.0 / T
        log(f"[{c}] env through gymnasium.make with ControllerPolicy")
        _env_episode(c, 0.1)
        env_runs = [_env_episode(c, T) for _ in range(max(1, repeats // 2))]
        env_s = statistics.median(r["seconds"] for r in env_runs)
        row["env_episode_s"] = env_s * 20.0 / T
        row["env_steps_per_s"] = env_runs[0]["steps"] / env_s
        row["batch"] = {}
        for n in lanes:
            inputs = _batch_inputs(c, n, T)
            reps = repeats if n <= 256 else 2
            wall = _median_time(lambda inputs=inputs: _run(inputs), reps)
            tracemalloc.start()
            _run(inputs)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            row["batch"][str(n)] = {"wall_s": wall, "episodes_per_s": n / (wall * 20.0 / T),
                                    "peak_mb": peak / 2**20}
            log(f"[{c}] batch {n:5d} lanes: {n / (wall * 20.0 / T):8.1f} episodes/s (20 s each)")
        best = max(row["batch"].values(), key=lambda b: b["episodes_per_s"])
        row["batched_episodes_per_s"] = best["episodes_per_s"]
        row["speedup_single_vs_naive"] = row["naive_episode_s"] / row["single_episode_s"]
        row["identity"] = _identity(c, min(T, 5.0))
        if c in TARGETS["batched_episodes_per_s"]:
            n = 64 if quick else 256
            log(f"[{c}] scalar / exact / fast cores, PCG64 and Philox noise, side by side, {n} lanes, "
                "one seed per lane")
            row["cores"] = cores_side_by_side(c, n, T, repeats)
            log(f"[{c}] the same, seeds 0-{SHARED_SEEDS - 1} repeated (the tuner's common random numbers)")
            row["cores_shared"] = cores_side_by_side(c, n, T, repeats, n_seeds=SHARED_SEEDS)
        res["controllers"][c] = row
    n_mem = 1024 if quick else 4096
    res["metrics_only"] = {}
    for core in ("scalar", "fast"):
        log(f"metrics-only path, sli, {n_mem} lanes, core {core}")
        res["metrics_only"][core] = _metrics_only("sli", n_mem, T, core)
    log("env.step against CartPole-v1")
    res["env_step"] = env_step_benchmark(steps=2_000 if quick else 20_000, lanes=64)
    log("compile times (fresh processes, empty then warm cache)" if not quick else
        "compile times: skipped in --quick (a cold compile alone takes longer than the quick run)")
    res["compile"] = _compile_times() if not quick else None
    res["tune"] = {}
    for key, (core, storage) in TUNE_ROWS.items():
        log(f"tune --controller sli --traj 1 --sampler cma --restarts {TUNE_RESTARTS} --seeds 1 "
            f"--core {core}, {storage} study")
        res["tune"][key] = _tune_rate(16 if quick else 128, core, storage)
    log("substeps: default against 10")
    res["substeps"] = _substeps_fidelity(reported_controllers() if not quick else ("c4",),
                                         (1, 2, 3) if not quick else (1,))
    ctrls = res["controllers"]
    res["summary"] = {
        "single_episode_speedup_vs_naive": {c: ctrls[c]["speedup_single_vs_naive"] for c in ctrls},
        "batched_episodes_per_s": {c: ctrls[c]["batched_episodes_per_s"] for c in ctrls},
        "lane_core_episodes_per_s": {c: {name: ctrls[c]["cores"][name]["episodes_per_s"]
                                         for name in VARIANT_NAMES}
                                     for c in ctrls if "cores" in ctrls[c]},
        "env_step_vs_cartpole": res["env_step"]["capri_make_us"] / res["env_step"]["cartpole_make_us"],
        "env_reset_us": {i: v for i, v in res["env_step"]["resets"]["reset_us"].items()
                         if i != "CartPole-v1"},
        "env_step_with_resets_vs_cartpole": res["env_step"]["resets"]["step_with_resets_vs_cartpole"],
        "metrics_only_peak_mb": {core: r["peak_mb"] for core, r in res["metrics_only"].items()},
        "tune_gain_vectors_per_s": {key: r["vectors_per_s"] for key, r in res["tune"].items()},
        "cold_compile_s": res["compile"]["cold_compile_s"] if res["compile"] else None,
        "cold_tile_s": res["compile"]["cold_tile_fast_s"] if res["compile"] else None,
        "cached_start_s": res["compile"]["cached_start_s"] if res["compile"] else None,
        "substeps_max_abs_e12_rad": max(res["substeps"].values()),
        "physics_identical_env_single_batch": all(ctrls[c]["identity"]["identical"] for c in ctrls),
    }
    res.update(res.pop("summary"))
    return res


def _verdict(value: float, target: float, higher_is_better: bool) -> str:
    ok = value >= target if higher_is_better else value <= target
    if ok:
        return "met"
    factor = target / value if higher_is_better else value / target
    return f"missed by {factor:.1f}x"


def format_markdown(res: dict[str, Any], provenance: dict[str, Any]) -> str:
    """The benchmark as a markdown report."""
    mode = "quick (short episodes, CI smoke test: not for judging speed)" if res["quick"] else "full"
    lines = ["# capri bench", "",
             f"Mode: {mode}. Episode rows are per 20 s episode (measured on {res['T']} s, scaled); "
             f"medians of {res['repeats']} repeats. Naive baseline measured on {res['naive_T']} s "
             "and scaled to 20 s.", "",
             "| controller | path | wall per 20 s episode | episodes/s | env-steps/s | vs naive | peak MB |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for c, row in res["controllers"].items():
        naive = row["naive_episode_s"]
        lines.append(f"| {c} | naive (solve_ivp per hold, interpreted law) | {naive:.1f} s | "
                     f"{1 / naive:.3f} | {20000 / naive:.0f} | 1 | |")
        lines.append(f"| {c} | env via gymnasium.make + ControllerPolicy | {row['env_episode_s']:.3f} s | "
                     f"{1 / row['env_episode_s']:.2f} | {row['env_steps_per_s']:.0f} | "
                     f"{naive / row['env_episode_s']:.0f}x | |")
        lines.append(f"| {c} | one compiled episode | {row['single_episode_s'] * 1e3:.1f} ms | "
                     f"{1 / row['single_episode_s']:.1f} | {20000 / row['single_episode_s']:.3g} | "
                     f"{naive / row['single_episode_s']:.0f}x | |")
        for n, b in row["batch"].items():
            per = 1 / b["episodes_per_s"]
            lines.append(f"| {c} | batched, {n} lanes | {per * 1e3:.2f} ms | {b['episodes_per_s']:.1f} | "
                         f"{20000 * b['episodes_per_s']:.3g} | {naive / per:.0f}x | {b['peak_mb']:.0f} |")
    lines += ["", "## The lane-vector core against the scalar core (same lanes, interleaved)", "",
              "`core+philox`: the counter-based noise instead of PCG64 (another random sequence, the "
              "same statistics). Seeds: one per lane, or 0-7 repeated as the tuner's common random "
              "numbers, where lanes of one seed share their PCG64 draws.", "",
              "| controller | lanes | seeds | core | episodes/s (20 s) | ns per lane-period | vs scalar |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for c, row in res["controllers"].items():
        for key, seeds in (("cores", "one per lane"), ("cores_shared", f"0-{SHARED_SEEDS - 1} repeated")):
            for name in VARIANT_NAMES if key in row else ():
                b = row[key][name]
                lines.append(f"| {c} | {row[key]['lanes']} | {seeds} | {name} | {b['episodes_per_s']:.1f} | "
                             f"{b['ns_per_lane_period']:.0f} | {b['vs_scalar']:.2f}x |")
    lines += ["", "## The metrics-only path (`run_scenario(traces=False)`): blocks of lanes, traces "
              "dropped", "",
              "| controller | lanes | T (s) | core | lanes per block | peak MB (tracemalloc) "
              "| episodes/s (20 s) | failed |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for core, r in res["metrics_only"].items():
        lines.append(f"| sli | {r['lanes']} | {r['T']:g} | {core} | {r['block']} | {r['peak_mb']:.0f} | "
                     f"{r['episodes_per_s']:.1f} | {r['failed']}/{r['lanes']} |")
    e = res["env_step"]
    lines += ["", "## env.step against CartPole-v1 (median per step, same process)", "",
              "| env | through gymnasium.make | unwrapped |", "| --- | --- | --- |",
              f"| CapriArm-v0 (paper artefacts) | {e['capri_make_us']:.2f} us | "
              f"{e['capri_unwrapped_us']:.2f} us |",
              f"| CartPole-v1 | {e['cartpole_make_us']:.2f} us | {e['cartpole_unwrapped_us']:.2f} us |",
              f"| CapriArm vector env, {e['lanes']} lanes | {e['capri_vector_us']:.1f} us per step | "
              f"{e['capri_vector_per_lane_us']:.2f} us per lane |"]
    r = e["resets"]
    lines += ["", "env.reset (median, seedless) and env.step in a loop that resets after every episode "
              f"end, resets included (mean over {r['steps']} random actions), through gymnasium.make, "
              "side by side:", "",
              "| env | reset | vs CartPole | step with resets | vs CartPole | resets |",
              "| --- | --- | --- | --- | --- | --- |"]
    for i in r["reset_us"]:
        ratios = (("1", "1") if i == "CartPole-v1" else
                  (f"{r['reset_vs_cartpole'][i]:.2f}", f"{r['step_with_resets_vs_cartpole'][i]:.2f}"))
        lines.append(f"| {i} | {r['reset_us'][i]:.2f} us | {ratios[0]} | "
                     f"{r['step_with_resets_us'][i]:.2f} us | {ratios[1]} | {r['resets'][i]} |")
    cp = res["compile"]
    startup = ["- start-up: not measured in --quick"] if cp is None else [
        f"- cold (empty numba cache): first batched run {cp['cold_core_s']:.1f} s + first env step "
        f"{cp['cold_env_s']:.1f} s = {cp['cold_compile_s']:.1f} s",
        f"- cached start (import + first run + first env step): {cp['cached_start_s']:.2f} s "
        f"(import {cp['import_s']:.2f} s)",
        f"- lane-vector kernels (C4, paper artefacts), first run after the scalar one: cold exact "
        f"{cp['cold_tile_exact_s']:.1f} s, cold fast {cp['cold_tile_fast_s']:.1f} s; cached "
        f"{cp['cached_tile_exact_s']:.2f} s and {cp['cached_tile_fast_s']:.2f} s"]
    tune = [f"- tune --controller sli --traj 1 --sampler cma --restarts {r['restarts']} --seeds 1 --core "
            f"{r['core']}{' --storage journal:///...' if r['storage'] == 'journal' else ''}: {r['trials']} "
            f"trials, study phase {r['study_s']:.2f} s = {r['vectors_per_s']:.0f} gain "
            f"vectors/s (whole command {r['wall_s']:.1f} s with stage 1, the exact-core held-out runs, "
            f"transfer and plots). The same vectors side by side: the evaluator alone {r['eval_s']:.2f} s "
            f"({r['eval_vectors_per_s']:.0f}/s), of which the core {r['sim_s']:.2f} s "
            f"({r['sim_vectors_per_s']:.0f}/s) and the metrics {r['metrics_s']:.2f} s; bookkeeping (ask, "
            f"tell, criteria, study writes) the other {r['bookkeeping_s']:.2f} s "
            f"({r['bookkeeping_s'] / r['study_s']:.0%} of the study phase)"
            for r in res["tune"].values()]
    lines += ["", "## Start-up and the rest", "", *startup, *tune,
              f"- substeps: max |e12| of the default against 10 substeps over 20 s, ideal sensors: "
              f"{res['substeps_max_abs_e12_rad']:.1e} rad (worst of {len(res['substeps'])} runs)",
              f"- env, single episode and batched lane 0 give identical err1/err2 for seed 0: "
              f"{res['physics_identical_env_single_batch']}"]
    lines += ["", "## Targets", "", "| target | value | goal | verdict |", "| --- | --- | --- | --- |"]
    for c in res["controllers"]:
        v = res["single_episode_speedup_vs_naive"][c]
        lines.append(f"| single episode vs naive, {c} | {v:.0f}x | >= 1000x | {_verdict(v, 1000, True)} |")
    for c, goal in TARGETS["batched_episodes_per_s"].items():
        v = res["batched_episodes_per_s"][c]
        lines.append(f"| batched episodes/s, {c} | {v:.0f} | >= {goal:.0f} | {_verdict(v, goal, True)} |")
        fast_goal, ratio_goal = TARGETS["lane_fast_episodes_per_s"][c], TARGETS["lane_exact_vs_scalar"]
        for key, seeds in (("cores", "one seed per lane"), ("cores_shared", "shared seeds")):
            cores = res["controllers"][c].get(key)
            if cores is None:
                continue
            for name in ("fast", "fast+philox"):
                v = cores[name]["episodes_per_s"]
                lines.append(f"| batched episodes/s, {c}, lane-vector {name}, {cores['lanes']} lanes, "
                             f"{seeds} | {v:.0f} | >= {fast_goal:.0f} | {_verdict(v, fast_goal, True)} |")
            v = cores["exact"]["vs_scalar"]
            lines.append(f"| lane-vector exact against scalar, {c}, same lanes, {seeds} | {v:.2f}x | "
                         f">= {ratio_goal:.0f}x | {_verdict(v, ratio_goal, True)} |")
    mem = next(iter(res["metrics_only"].values()))
    mem_name = f"metrics-only peak memory, {mem['lanes']} lanes x {mem['T']:g} s"
    rows = [*[(f"{mem_name}, {core}", v, "< 100 MB at 4096 x 20 s", 100.0, False, "{:.0f} MB")
              for core, v in res["metrics_only_peak_mb"].items()],
            ("env.step / CartPole step", res["env_step_vs_cartpole"], "<= 1", 1.0, False, "{:.2f}"),
            *[(f"env.reset, {i.removeprefix('capri_gym/')}", v, "<= 10 us", TARGETS["env_reset_us"], False,
               "{:.1f} us") for i, v in res["env_reset_us"].items()],
            *[(f"env.step with resets / CartPole's, {i.removeprefix('capri_gym/')}", v, "<= 1",
               TARGETS["env_step_with_resets_vs_cartpole"], False, "{:.2f}")
              for i, v in res["env_step_with_resets_vs_cartpole"].items()],
            ("cold compile", res["cold_compile_s"], "< 15 s", 15.0, False, "{:.1f} s"),
            ("cold compile, one lane-vector kernel (c4 fast)", res["cold_tile_s"], "< 15 s", 15.0, False,
             "{:.1f} s"),
            ("cached start", res["cached_start_s"], "< 2 s", 2.0, False, "{:.2f} s"),
            *[(f"tune gain vectors/s, {key}", v, f">= {TARGETS['tune_gain_vectors_per_s']:.0f}",
               TARGETS["tune_gain_vectors_per_s"], True, "{:.0f}")
              for key, v in res["tune_gain_vectors_per_s"].items()],
            ("substeps fidelity", res["substeps_max_abs_e12_rad"], "<= 1e-6 rad", 1e-6, False, "{:.1e}")]
    for name, v, goal, t, hib, fmt in rows:
        if v is None:
            lines.append(f"| {name} | not measured | {goal} | - |")
        else:
            lines.append(f"| {name} | {fmt.format(v)} | {goal} | {_verdict(v, t, hib)} |")
    lines += ["", "Where a control period's time goes, stage by stage: "
              "`python -m capri_gym.bench.period_profile` (last run: `results/period_profile.md`)."]
    lines += ["", "## Provenance", "", "```json", json.dumps(provenance, indent=2), "```", ""]
    return "\n".join(lines)
