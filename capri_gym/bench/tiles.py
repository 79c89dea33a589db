"""Side by side in one run: the scalar core (``run_batch``) against the lane-vector core
(``run_tiles``, exact and fast trig), on the same lanes.

``python -m capri_gym.bench.tiles [controller] [profile] [lanes] [T] [threads] [seeds]``
(defaults sli paper 256 5 1 and one seed per lane; ``seeds`` 8 repeats seeds 0-7 over the
lanes, as the tuner does) prints, per core and noise (``suite.VARIANTS``: the three cores on
PCG64, the lane cores on Philox), episodes/s (scaled to 20 s episodes), ns per lane-period
and the ratio to the scalar core: medians of 5 interleaved repeats, after one
warm-up call each (compiles on first use). The measurement is the one of ``capri bench``
(:func:`capri_gym.bench.suite.cores_side_by_side`), on trajectory 1 with the paper gains.
"""

from __future__ import annotations

import sys

import numba


def main(argv: list[str] | None = None) -> None:
    """Run the comparison (arguments as the module docstring)."""
    from capri_gym.bench.suite import VARIANT_NAMES, cores_side_by_side

    args = list(sys.argv[1:] if argv is None else argv) + [None] * 6
    controller, profile = args[0] or "sli", args[1] or "paper"
    lanes, T, threads = int(args[2] or 256), float(args[3] or 5.0), int(args[4] or 1)
    n_seeds = int(args[5]) if args[5] else lanes
    numba.set_num_threads(threads)
    res = cores_side_by_side(controller, lanes, T, 5, profile, n_seeds)
    print(f"{controller} {profile}: {lanes} lanes x {T} s, {threads} thread(s), seeds 0-{n_seeds - 1}")
    for name in VARIANT_NAMES:
        b = res[name]
        print(f"  {name:12s} {b['episodes_per_s']:8.1f} episodes/s (20 s)  "
              f"{b['ns_per_lane_period']:6.0f} ns/lane-period  {b['vs_scalar']:5.2f}x")


if __name__ == "__main__":
    main()
