"""Benchmarks: every speed measurement of the package in one place.

==========================  ====================================================================
:mod:`~.suite`              ``capri bench``: naive baseline, env, single and batched episodes,
                            CartPole, compile and start times, tune rate (``results/bench.md``)
:mod:`~.env_step`           ``env.step`` against CartPole-v1 (``python -m capri_gym.bench.env_step``)
:mod:`~.period_profile`     where a control period's time goes, stage by stage
                            (``python -m capri_gym.bench.period_profile``)
:mod:`~.sb3_vec`            SB3 vector-env throughput, native adapter against ``DummyVecEnv``
                            (``python -m capri_gym.bench.sb3_vec``; needs the ``rl`` extra)
==========================  ====================================================================
"""

from capri_gym.bench.suite import format_markdown, naive_episode, run_bench

__all__ = ["run_bench", "format_markdown", "naive_episode"]
