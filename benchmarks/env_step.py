"""Benchmark: median ``env.step`` time of CapriArm-v0 against CartPole-v1 in the same run.

Usage: ``python benchmarks/env_step.py [steps] [lanes]``.
"""

import sys

from capri_gym.env.bench import env_step_benchmark, format_benchmark

if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    print(format_benchmark(env_step_benchmark(*args)))
