"""``capri rl``: train SB3 agents on the Capri env, evaluate them, compare them with controllers.

* ``capri rl train --algo {sac,td3,ppo} --traj N [--timesteps N] [--residual CONTROLLER
  [--gains FILE|paper|paper:N] [--residual-scale S]] [--artefacts PROFILE] [--set DOTTED=VALUE]
  [--seed S] [--out DIR]``
* ``capri rl eval MODEL [--traj 1 2 3] [--seeds K] [--out DIR]``: the agent's transfer matrix.
* ``capri rl score MODEL|CONTROLLER [--gains paper|tuned|FILE] [--out FILE]``: the benchmark
  score (trajectories x seeds x perturbations, :mod:`capri_gym.rl.score`), one leaderboard row.
* ``capri rl baselines RUNS [--out DIR]``: seed sets scored on their rungs beside the
  controllers, with IQM and intervals (:mod:`capri_gym.rl.baselines`); ``--report-only``
  rewrites the report from its ``baselines.json``.
* ``capri rl compare RUN ... [--controllers ...] [--out DIR]``: paper gains, tuned gains and
  agents, one row each, on every trajectory (``results/rl/README.md``).

Needs the ``rl`` extra (``pip install -e '.[rl]'``: stable-baselines3 and a CPU torch).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from capri_gym.cli import UsageError
from capri_gym.commands.checks import GAINS_FILE_HELP, SET_HELP, episode_length, scenario_sets, writable_dir
from capri_gym.controllers import controller_names, reported_controllers
from capri_gym.trajectories import paper_trajectory

RL_RESERVED = {"trajectory": "--traj", "sim.T": "--episode-length"}
"""Scenario fields the rl commands set with their own options."""
HELP = "reinforcement learning: train SB3 agents (plain or residual), evaluate, compare with controllers"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Subcommands ``train``, ``eval`` and ``compare``."""
    sub = parser.add_subparsers(dest="rl_command", required=True, parser_class=type(parser))
    t = sub.add_parser("train", help="train an agent; writes model, config, provenance, curves")
    t.add_argument("--algo", required=True, choices=("sac", "td3", "ppo"))
    t.add_argument("--traj", default="1", help="training trajectory: 1, 2, 3 or a user file (default 1)")
    t.add_argument("--timesteps", type=int, default=None,
                   help="training steps of 1 ms (default: the hyper-parameter file's n_timesteps, "
                        "else 20000)")
    t.add_argument("--hyperparams", default="zoo", metavar="zoo|none|DIR",
                   help="hyper-parameters in the RL Zoo layout: zoo (default: configs/rl/hyperparams/"
                        "<algo>.yml, the entry of the env id when there is one), a folder of <algo>.yml "
                        "files, or none; an option given on the command line wins")
    t.add_argument("--residual", default=None, metavar="CONTROLLER",
                   help=f"residual RL on this controller ({', '.join(controller_names())})")
    t.add_argument("--gains", default="paper", metavar="FILE|paper|paper:N",
                   help="gains of the residual's controller (default: the paper's, training trajectory); "
                        "a gains file is " + GAINS_FILE_HELP)
    t.add_argument("--residual-scale", type=float, default=0.1, metavar="S",
                   help="correction = S x action, units of 2.4 A (default 0.1)")
    t.add_argument("--artefacts", default="paper", metavar="PROFILE", help="artefact profile (default paper)")
    t.add_argument("--seed", type=int, default=0, help="seed of torch, SB3 and the env (default 0)")
    t.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="a seed set: one run per training seed, one after another, each in "
                        "<out>/seed-<S> (<out> default results/rl/runs/<name without the seed>); "
                        "score them with `capri rl score <out>`")
    t.add_argument("--workers", type=int, default=1, metavar="N",
                   help="train a seed set's runs in N processes at once (default 1; one torch thread each, "
                        "so up to the cores)")
    t.add_argument("--episode-length", type=float, default=2.0, metavar="S",
                   help="training episode length (s, default 2); evaluations always last 20 s")
    t.add_argument("--n-envs", type=int, default=0, metavar="N", help="env lanes (default 1; PPO 8)")
    t.add_argument("--eval-every", type=int, default=0, metavar="N",
                   help="timesteps between 20 s evaluations (default timesteps / 4)")
    t.add_argument("--eval-seeds", type=int, default=1, metavar="K",
                   help="seeds per evaluation (default 1; 0: none)")
    t.add_argument("--variant", default=None, metavar="ID",
                   help="a registered env variant, e.g. CapriArm-Ideal-v0: its reward cap, action repeat, "
                        "scaled observation, artefacts and episode length (then --artefacts, "
                        "--episode-length and --cost-cap do not apply)")
    t.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env keyword argument that differs from the variant's, e.g. action_repeat=1 "
                        "(repeatable; an ablation)")
    t.add_argument("--set", action="append", default=None, metavar="DOTTED=VALUE",
                   help=SET_HELP + " (the env's scenario_overrides)")
    t.add_argument("--raw-observation", action="store_true",
                   help="the agent sees the env's observation unscaled (an ablation; "
                        "with --env obs_scaling=null)")
    t.add_argument("--normalize-reward", action="store_true",
                   help="train on rewards divided by a running std of the return (SB3 VecNormalize)")
    t.add_argument("--wall-budget", type=float, default=None, metavar="S",
                   help="stop training after S seconds of wall time (evaluations included)")
    t.add_argument("--cost-cap", default=None, metavar="C|none",
                   help="training reward: cap of each tracking term per step (default 2.5 = a 0.5 rad "
                        "error, none with --variant; none: the env's reward)")
    t.add_argument("--net", default=None, metavar="H1,H2",
                   help="hidden layers (default: the hyper-parameter file's net_arch, else 64,64)")
    t.add_argument("--hyper", action="append", default=[], metavar="KEY=VALUE",
                   help="SB3 hyperparameter override, e.g. learning_rate=1e-3 (repeatable)")
    t.add_argument("--out", default=None, metavar="DIR",
                   help="run directory (default results/rl/runs/<algo>[-res-<ctrl>]-traj<N>-s<seed>)")
    t.set_defaults(_rl=_train)

    e = sub.add_parser("eval", help="metrics of a trained agent on every trajectory (transfer matrix)")
    e.add_argument("model", metavar="MODEL", help="a run directory of `capri rl train` or its model.zip")
    e.add_argument("--traj", nargs="+", default=["1", "2", "3"], help="trajectories (default 1 2 3)")
    e.add_argument("--seeds", type=int, default=4, metavar="K", help="noise seeds 0..K-1 (default 4)")
    e.add_argument("--artefacts", default=None, metavar="PROFILE", help="default: the training profile")
    e.add_argument("--set", action="append", default=None, metavar="DOTTED=VALUE",
                   help=SET_HELP + " (over the training run's own)")
    e.add_argument("--out", default=None, metavar="DIR",
                   help="write eval.json here (default: the run dir, where `compare` reuses it)")
    e.set_defaults(_rl=_eval)

    s = sub.add_parser("score", help="the benchmark score of an agent or a controller (one leaderboard row)")
    s.add_argument("policy", metavar="MODEL|CONTROLLER",
                   help="a run directory of `capri rl train` (or its model.zip), a seed set of "
                        "`capri rl train --seeds` (one row, its seeds pooled), or a controller name")
    s.add_argument("--gains", default="paper", metavar="paper|tuned|FILE",
                   help="a controller's gains: the paper's (each trajectory's column), the tuned "
                        "trajectory-1 gains of results/tuning, or a gains file (default paper)")
    s.add_argument("--traj", nargs="+", default=["1", "2", "3"], help="trajectories (default 1 2 3)")
    s.add_argument("--seeds", type=int, default=4, metavar="K", help="noise seeds 0..K-1 (default 4)")
    s.add_argument("--name", default=None, help="the row's label (default: from the policy)")
    s.add_argument("--out", default="results/rl/leaderboard.json", metavar="FILE",
                   help="leaderboard JSON to add the row to; the .md beside it is rewritten "
                        "(default results/rl/leaderboard.json)")
    s.set_defaults(_rl=_score)

    b = sub.add_parser("baselines", help="score seed sets on their rungs beside the controllers: IQM, "
                                         "intervals, performance profiles, learning curves")
    b.add_argument("runs", metavar="RUNS", nargs="?", default=None,
                   help="a seed set (folder of seed-<S>/ run directories) or a folder of seed sets")
    b.add_argument("--out", default="results/rl/baselines", metavar="DIR",
                   help="report folder (default results/rl/baselines)")
    b.add_argument("--report-only", action="store_true",
                   help="rewrite the report in --out from its baselines.json (statistics recomputed from "
                        "the stored episodes, no policy run; RUNS not needed)")
    b.set_defaults(_rl=_baselines)

    c = sub.add_parser("compare", help="table: paper gains, tuned gains, agents, per trajectory")
    c.add_argument("runs", nargs="*", metavar="RUN", help="run directories of trained agents")
    c.add_argument("--controllers", nargs="+", default=list(reported_controllers()),
                   help="classical rows (paper gains, and tuned gains where a best.json exists)")
    c.add_argument("--traj", nargs="+", default=["1", "2", "3"], help="trajectories (default 1 2 3)")
    c.add_argument("--seeds", type=int, default=4, metavar="K", help="noise seeds 0..K-1 (default 4)")
    c.add_argument("--artefacts", default="paper", metavar="PROFILE", help="artefact profile (default paper)")
    c.add_argument("--tuned-root", default="results", metavar="DIR",
                   help="tuned gains: DIR/tuning/<ctrl>_traj1/best.json or DIR/<ctrl>/traj1/<run>/best.json "
                        "(default results)")
    c.add_argument("--notes", default=None, metavar="FILE", help="markdown appended to the README")
    c.add_argument("--out", default=None, metavar="DIR", help="write README.md, comparison.json/.csv here")
    c.set_defaults(_rl=_compare)


def run(args: argparse.Namespace) -> int:
    """Dispatch to the subcommand (after checking its outputs and that the rl extra is installed)."""
    _check_args(args)
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"the rl extra is not installed ({exc.name} missing): "
                         "pip install -e '.[rl]'") from None
    return int(args._rl(args) or 0)


def _check_args(args: argparse.Namespace) -> None:
    """What can be checked without the rl extra: counts, trajectories and output folders."""
    from capri_gym.trajectories import make_reference

    for flag in ("timesteps", "seeds"):
        value = getattr(args, flag, None)
        if isinstance(value, int) and value < 1:
            raise UsageError(f"--{flag.replace('_', '-')} {value}: expected an integer >= 1")
    seeds = getattr(args, "seeds", None) if args.rl_command == "train" else None
    workers = getattr(args, "workers", 1) if args.rl_command == "train" else 1
    if workers < 1 or (workers > 1 and seeds is None):
        raise UsageError(f"--workers {workers}: expected an integer >= 1, above 1 only with --seeds")
    if seeds is not None:
        bad = [s for s in seeds if s < 0]
        if bad or len(set(seeds)) != len(seeds):
            raise UsageError(f"--seeds {' '.join(map(str, seeds))}: expected distinct integers >= 0")
    for flag in ("n_envs", "eval_every", "eval_seeds"):  # eval_seeds 0: no periodic evaluation
        value = getattr(args, flag, None)
        if value is not None and value < 0:
            raise UsageError(f"--{flag.replace('_', '-')} {value}: expected an integer >= 0 (0: default)")
    if getattr(args, "episode_length", None) is not None:
        episode_length(args.episode_length, "--episode-length")
    traj = getattr(args, "traj", [])
    trajs = traj if isinstance(traj, list) else [traj]
    for t in trajs:
        make_reference(_traj(t))
    if getattr(args, "notes", None) and not Path(args.notes).is_file():
        raise UsageError(f"--notes {args.notes!r}: not an existing file")
    if args.out:
        writable_dir(str(Path(args.out).parent) if args.rl_command == "score" else args.out, "--out")


def _numbers(options: dict[str, Any]) -> dict[str, Any]:
    """YAML reads ``5e-4`` as a string (no dot): make such values numbers."""
    out = {}
    for key, value in options.items():
        try:
            out[key] = float(value) if isinstance(value, str) else value
        except ValueError:
            out[key] = value
    return out


def _traj(value: str) -> Any:
    n = paper_trajectory(value)
    return n if n is not None else value


def _zoo(args: argparse.Namespace) -> dict[str, Any]:
    """The RL Zoo entry of the run's env id (``--hyperparams``) as RLConfig options, or {}."""
    from capri_gym.rl.zoo import hyperparams_dir, to_rl_options, zoo_entry

    if args.hyperparams == "none":
        return {}
    folder = hyperparams_dir() if args.hyperparams == "zoo" else Path(args.hyperparams)
    env_id = args.variant or "CapriArm-v0"
    entry = zoo_entry(args.algo, env_id, folder)
    if entry is None:
        if args.hyperparams != "zoo":
            raise UsageError(f"--hyperparams {args.hyperparams!r}: no entry for {env_id} in "
                             f"{folder / (args.algo + '.yml')}; allowed: zoo, none or a folder with one")
        return {}
    try:
        return to_rl_options(entry, f"{folder / (args.algo + '.yml')}: {env_id}")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _train(args: argparse.Namespace) -> int:
    import dataclasses

    from capri_gym.rl import train

    config = train_config(args)
    if args.seeds is None:
        train(config, Path(args.out) if args.out else Path("results/rl/runs") / config.name)
        return 0
    set_name = config.name.removesuffix(f"-s{config.seed}")
    root = Path(args.out) if args.out else Path("results/rl/runs") / set_name
    jobs = [(dataclasses.replace(config, seed=seed), root / f"seed-{seed}") for seed in args.seeds]
    if args.workers == 1:
        for job in jobs:
            train(*job)
        return 0
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=spawn) as pool:
        for future in [pool.submit(_train_seed, *job) for job in jobs]:
            future.result()
    return 0


def _train_seed(config: Any, out: Path) -> None:
    """One run of a seed set in a worker process (its log lines prefixed by its seed), on one
    numba thread as on one torch thread: N workers use N cores."""
    import numba

    from capri_gym.rl import train

    numba.set_num_threads(1)
    train(config, out, log=lambda line: print(f"[seed {config.seed}] {line}", flush=True))


def train_config(args: argparse.Namespace) -> Any:
    """The :class:`capri_gym.rl.RLConfig` of ``capri rl train``'s arguments: the hyper-parameter
    file's entry of the env id, the options given on the command line over it."""
    from capri_gym.commands.simulate import parse_options
    from capri_gym.rl import Residual, RLConfig

    zoo = _zoo(args)
    try:
        net = tuple(int(n) for n in args.net.split(",")) if args.net else zoo.get("net_arch", (64, 64))
    except ValueError:
        raise UsageError(f"--net {args.net!r}: expected comma-separated layer sizes, e.g. 64,64") from None
    traj = _traj(args.traj)
    residual = None
    if args.residual is not None:
        residual = Residual.resolve(args.residual, args.gains, paper_trajectory(traj) or 1,
                                    args.residual_scale)
    cap_arg = args.cost_cap if args.cost_cap is not None else ("none" if args.variant else "2.5")
    try:
        cost_cap = None if cap_arg.strip().lower() == "none" else float(cap_arg)
    except ValueError:
        raise UsageError(f"--cost-cap {args.cost_cap!r}: expected a number or 'none'") from None
    timesteps = args.timesteps if args.timesteps is not None else zoo.get("timesteps", 20_000)
    hyper = {**zoo.get("hyperparams", {}), **_numbers(parse_options(args.hyper))}
    config = RLConfig(algo=args.algo, traj=traj, timesteps=timesteps, seed=args.seed,
                      artefacts=args.artefacts, residual=residual, episode_length=args.episode_length,
                      n_envs=args.n_envs or zoo.get("n_envs", 0), eval_every=args.eval_every,
                      eval_seeds=args.eval_seeds, net_arch=net, cost_cap=cost_cap, hyperparams=hyper,
                      variant=args.variant, env_overrides=_numbers(parse_options(args.env)),
                      wall_budget_s=args.wall_budget, normalize_reward=args.normalize_reward,
                      raw_observation=args.raw_observation,
                      scenario=scenario_sets(args.set, reserved=RL_RESERVED))
    return config


def _eval(args: argparse.Namespace) -> int:
    import time

    from capri_gym.provenance import provenance, write_json
    from capri_gym.rl import agent_act, load_agent, transfer
    from capri_gym.rl.compare import transfer_text

    model, config, run_dir = load_agent(args.model)
    artefacts = args.artefacts or config.artefacts
    env_kwargs = {**config.env_kwargs(), "artefacts": artefacts}
    del env_kwargs["trajectory"], env_kwargs["episode_length"]
    sets = scenario_sets(args.set, reserved=RL_RESERVED)
    if sets:
        env_kwargs["scenario_overrides"] = {**env_kwargs.get("scenario_overrides", {}), **sets}
    trajs, seeds = [_traj(t) for t in args.traj], list(range(args.seeds))
    t0 = time.perf_counter()
    matrix = transfer(agent_act(model, config.residual, config.raw_observation), trajs, seeds, env_kwargs)
    wall = time.perf_counter() - t0
    print(f"{config.name}: trained {config.timesteps} steps on trajectory {config.traj}; "
          f"seeds {seeds}, artefacts {artefacts}, 20 s episodes")
    print(transfer_text(matrix))
    out = Path(args.out) if args.out else run_dir
    path = write_json(out / "eval.json", {"agent": config.name, "config": config.to_dict(),
                                          "artefacts": artefacts, "seeds": seeds, "wall_s": wall,
                                          "set": sets,
                                          "matrix": matrix,
                                          "provenance": provenance(seeds=seeds)})
    print(f"wrote {path}")
    return 0


def _baselines(args: argparse.Namespace) -> int:
    from capri_gym.rl.baselines import build, report_only

    if args.report_only:
        if args.runs is not None:
            raise UsageError(f"RUNS {args.runs!r} with --report-only: the report is rewritten from "
                             f"{args.out}/baselines.json, give no RUNS")
    elif args.runs is None or not Path(args.runs).is_dir():
        raise UsageError(f"RUNS {args.runs!r}: not a folder (expected seed sets of `capri rl train --seeds`, "
                         "or --report-only)")
    try:
        report_only(Path(args.out)) if args.report_only else build(Path(args.runs), Path(args.out))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return 0


def _compare(args: argparse.Namespace) -> int:
    from capri_gym.rl.compare import compare

    compare(args.runs, controllers=args.controllers, trajs=[_traj(t) for t in args.traj],
            seeds=list(range(args.seeds)), artefacts=args.artefacts, tuned_root=Path(args.tuned_root),
            out=Path(args.out) if args.out else None,
            notes=Path(args.notes).read_text() if args.notes else "")
    return 0


def _score(args: argparse.Namespace) -> int:
    from capri_gym.provenance import provenance, write_json
    from capri_gym.rl import agent_act, load_agent
    from capri_gym.rl.baselines import seed_dirs
    from capri_gym.rl.score import (
        iqm_columns,
        row_slug,
        score_controller,
        score_policy,
        score_runs,
        tuned_gains,
        write_leaderboard,
        write_row,
    )

    trajs, seeds = [_traj(t) for t in args.traj], range(args.seeds)
    if args.policy in controller_names():
        gains: Any = args.gains
        source = gains
        if gains == "tuned":
            found = tuned_gains(args.policy)
            if found is None:
                raise UsageError(f"no tuned gains for {args.policy} under results/tuning")
            gains, source = found
        label = args.name or f"{args.policy.upper()} {'paper' if args.gains == 'paper' else args.gains} gains"
        row = {"policy": label, "kind": "controller", "controller": args.policy, "gains": gains,
               "gains_source": source, "budget": "-"}
        results = [score_controller(args.policy, gains, trajs, seeds)]
    else:
        run_dirs = seed_dirs(Path(args.policy)) or [Path(args.policy)]
        results, summaries = [], []
        for run_dir in run_dirs:
            model, config, run_dir = load_agent(run_dir)
            env_kwargs = config.env_kwargs()
            del env_kwargs["trajectory"], env_kwargs["episode_length"]
            summary_file = run_dir / "summary.json"
            summaries.append(json.loads(summary_file.read_text()) if summary_file.is_file() else {})
            results.append(score_policy(agent_act(model, config.residual, config.raw_observation), env_kwargs,
                                        trajs, seeds))
        steps = "/".join(sorted({str(s.get("timesteps", "?")) for s in summaries}))
        walls = [s.get("wall_s", float("nan")) for s in summaries]
        res = f" residual on {config.residual.controller.upper()}" if config.residual is not None else ""
        label = args.name or (f"{config.algo.upper()}{res} on {config.variant or 'CapriArm (unregistered)'}"
                              + (f" ({len(run_dirs)} seeds)" if len(run_dirs) > 1 else ""))
        row = {"policy": label, "kind": "agent", "run": str(Path(args.policy)), "config": config.to_dict(),
               "budget": f"{steps} steps, " + (f"{walls[0]:.0f} s" if len(walls) == 1 else
                                              f"median {float(np.median(walls)):.0f} s per seed")}
    per_seed = [res.pop("runs") for res in results]
    result = {**score_runs([r for runs in per_seed for r in runs]), **iqm_columns(per_seed),
              "eval_wall_s": sum(res["eval_wall_s"] for res in results), "protocol": results[0]["protocol"]}
    row = {**row, **result, "provenance": provenance(seeds=list(seeds))}
    out = Path(args.out)
    write_row(out, row)
    runs_path = out.parent / "scores" / (row_slug(row["policy"]) + ".json")
    write_json(runs_path, {"policy": row["policy"], "runs": [r for runs in per_seed for r in runs],
                           "seeds": row["seeds"]})
    md = write_leaderboard(out)
    print(f"{row['policy']}: score {row['score']:.4g}, IQM {row['iqm']:.4g} [{row['iqm_lo']:.4g}, "
          f"{row['iqm_hi']:.4g}] over {row['seeds']} seed(s) (failed {row['failed']}/{row['n']}, "
          f"err2 t1 exact {row['err2_t1_exact']}), {result['eval_wall_s']:.0f} s; "
          f"wrote {out}, {md}, {runs_path}")
    return 0


