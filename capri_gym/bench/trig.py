"""ns per lane of (cos x, sin x) in a compiled lane loop: libm against the polynomial.

Three kernels, each the loop the lane-vector core would run over a column of ``n`` angles
(``for j in range(n)``, float64 structure of arrays, ``error_model="numpy"``, no bounds
checks, no fastmath), repeated ``reps`` times inside the compiled function so the Python
call is not timed:

(a) ``math.cos`` + ``math.sin`` (the ``llvm.cos``/``llvm.sin`` intrinsics: vectorised by
    LLVM, then split back into one libm call per lane);
(b) ``capri_gym.model.dynamics.cos_sin`` (libm ``sincos`` in glibc), the exact mode;
(c) ``capri_gym.model.trig.cos_sin_poly``, the fast mode.

The three are timed in turn inside each repeat (side by side, so load from other processes
hits them alike); the script prints the median over the repeats and the ratios to (c).

    python -m capri_gym.bench.trig [--n 256] [--repeats 7] [--seconds 0.2]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from numba import njit

from capri_gym.model.dynamics import cos_sin
from capri_gym.model.trig import cos_sin_poly

_OPTS = {"error_model": "numpy", "boundscheck": False, "nogil": True}


@njit(**_OPTS, forceinline=True)
def _libm_cos_sin(x: float) -> tuple[float, float]:
    return math.cos(x), math.sin(x)


def _lane_kernel(trig):
    """The compiled lane loop ``kernel(x, c, s, reps)``: ``reps`` passes of (c, s) = trig(x).

    ``x`` (n,) angles (rad); ``c``, ``s`` (n,) outputs, overwritten on each pass.
    """

    @njit(**_OPTS)
    def lanes(x: np.ndarray, c: np.ndarray, s: np.ndarray, reps: int) -> None:
        n = x.shape[0]
        for _ in range(reps):
            for j in range(n):
                c[j], s[j] = trig(x[j])

    return lanes


lanes_math = _lane_kernel(_libm_cos_sin)
lanes_sincos = _lane_kernel(cos_sin)
lanes_poly = _lane_kernel(cos_sin_poly)

KERNELS = {"math.cos+math.sin": lanes_math, "dynamics.cos_sin (sincos)": lanes_sincos,
           "trig.cos_sin_poly": lanes_poly}


def main(argv: list[str] | None = None) -> None:
    """Time the three kernels and print ns per lane (median of the repeats) and the ratios.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default: ``sys.argv[1:]``); ``--help`` lists them.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256, help="lanes per loop (default 256)")
    ap.add_argument("--repeats", type=int, default=7, help="timed repeats (default 7)")
    ap.add_argument("--seconds", type=float, default=0.2, help="target time of one repeat per kernel")
    ap.add_argument("--range", type=float, default=40.0, help="angles uniform on [-R, R] (default 40 rad)")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    x = rng.uniform(-args.range, args.range, args.n)
    c, s = np.empty_like(x), np.empty_like(x)
    for fn in KERNELS.values():  # compile, warm up
        fn(x, c, s, 10)
    # the same number of passes for all: enough for `seconds` of the slowest kernel
    t0 = time.perf_counter()
    lanes_math(x, c, s, 1000)
    reps = max(1, int(args.seconds / ((time.perf_counter() - t0) / 1000)))

    times: dict[str, list[float]] = {k: [] for k in KERNELS}
    for _ in range(args.repeats):
        for name, fn in KERNELS.items():
            t0 = time.perf_counter()
            fn(x, c, s, reps)
            times[name].append((time.perf_counter() - t0) / (reps * args.n) * 1e9)

    poly = "trig.cos_sin_poly"
    print(f"n = {args.n} lanes, x uniform on [-{args.range:g}, {args.range:g}] rad, {reps} passes "
          f"a repeat, {args.repeats} repeats (median, min-max), ns per lane for cos and sin:")
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, v in times.items():
        ratios = [a / b for a, b in zip(v, times[poly])]
        print(f"  {name:28s} {med[name]:7.2f} ns  ({min(v):.2f}-{max(v):.2f})   "
              f"/ poly: {med[name] / med[poly]:5.2f}x (median of per-repeat ratios "
              f"{statistics.median(ratios):.2f}x)")


if __name__ == "__main__":
    main()
