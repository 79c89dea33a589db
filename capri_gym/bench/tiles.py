"""Side by side in one run: the scalar core (``run_batch``) against the lane-vector core
(``run_tiles``, exact and fast trig), on the lane inputs of one rollout.

``python -m capri_gym.bench.tiles [controller] [profile] [lanes] [T] [threads]`` prints, per
core, episodes/s (scaled to 20 s episodes), ns per lane-period and the ratio to the scalar
core: medians of 5 interleaved repeats, after one warm-up call each (compiles on first use).
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np


def main(argv: list[str] | None = None) -> None:
    """Run the comparison (arguments as the module docstring; defaults sli paper 256 5 1)."""
    import capri_gym.scenario as scenario
    from capri_gym.rollout import rollout_batch
    from capri_gym.sim import run_batch, tiles

    args = list(sys.argv[1:] if argv is None else argv) + [None] * 5
    controller, profile = args[0] or "sli", args[1] or "paper"
    lanes, T, threads = int(args[2] or 256), float(args[3] or 5.0), int(args[4] or 1)
    numba.set_num_threads(threads)
    captured: dict[str, tuple] = {}
    original = scenario.run_batch

    def grab(*a: object, **kw: object):
        captured["args"] = a
        return original(*a, **kw)

    scenario.run_batch = grab
    try:
        rollout_batch(controller, "paper", traj=1, seeds=np.arange(lanes) % 8, T=T,
                      saturation=(7.5, 7.5), artefacts=profile)
    finally:
        scenario.run_batch = original
    a = captured["args"]
    cores = {"scalar": lambda: run_batch(*a),
             "exact": lambda: tiles.run_tiles(*a, trig="exact"),
             "fast": lambda: tiles.run_tiles(*a, trig="fast")}
    for run in cores.values():
        run()
    times: dict[str, list[float]] = {m: [] for m in cores}
    for _ in range(5):
        for m, run in cores.items():
            t = time.perf_counter()
            run()
            times[m].append(time.perf_counter() - t)
    base = float(np.median(times["scalar"]))
    print(f"{controller} {profile}: {lanes} lanes x {T} s, {threads} thread(s), seeds 0-7")
    for m in cores:
        med = float(np.median(times[m]))
        print(f"  {m:6s} {lanes * T / 20.0 / med:8.1f} episodes/s (20 s)  "
              f"{med / (lanes * T * 1000) * 1e9:6.0f} ns/lane-period  {base / med:5.2f}x")


if __name__ == "__main__":
    main()
