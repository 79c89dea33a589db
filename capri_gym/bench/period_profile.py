"""Where a control period's time goes: the core's period built up stage by stage.

Usage: ``python -m capri_gym.bench.period_profile [controller ...] [--profile NAME] [--out FILE]``.

A profiler that samples Python frames (py-spy, line_profiler) sees one compiled call per
batch, so this script measures the compiled period itself. It compiles seven loops over a
20 s episode, each calling the core's own kernels (:mod:`capri_gym.sim.kernels`) and each
adding one stage to the previous loop, in the order of the period (capri-artefacts.md
section 3):

1. the plant alone, integrated under a torque that does not depend on the state;
2. the controller's law on the exact state (closed loop);
3. the measurement stages;
4. torque -> current command -> limit, DAC, delay (the actuator);
5. the error and command traces;
6. the divergence check;
7. the noise draws: the core's episode loop itself, ``kernels.period`` after
   ``kernels.draw_noise`` (the full period of the batched evaluator and the env).

The loops run interleaved, repeat after repeat, in one process, so that the machine's
drift hits every row alike; the table gives medians. Each stage's cost is the difference
to the row above. The stages form one chain of dependent floating-point operations (the
next state needs the measurement, the law and the actuator of this one), so a difference
is what the stage adds to that chain's latency, not its instruction count.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np
from numba import njit
from numba.typed import List

from capri_gym.artefacts.config import streams
from capri_gym.bench.suite import _batch_inputs
from capri_gym.provenance import provenance
from capri_gym.sim import kernels as kn
from capri_gym.sim.core import NFULL, lanes_kernel

STAGES = ("plant alone (open loop)", "+ law on the exact state", "+ measurement", "+ actuator",
          "+ traces", "+ divergence check", "+ noise draws (= the core's period)")


def _loop(cid: int, level: int):
    """The period with the first ``level`` < 7 stages of STAGES switched on."""

    @njit(nogil=True)
    def run(P, Pb, g, o, A, ref, x0, gp, gt, n_steps, substeps, Ts, err, cmd):
        S = np.empty(kn.NS)
        XI = np.zeros((1, kn.NXI))
        kn.reset_state(S)
        x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5])
        iunit = A[kn.A_IUNIT]
        for k in range(n_steps):
            r = ref[k]
            y = kn.measure(A, S, x, XI, 0, Ts) if level >= 3 else x
            if level >= 5:
                err[k, 0], err[k, 1], err[k, 2] = x[0] - r[0, 0], x[1] - r[1, 0], y[1] - r[1, 0]
            if level >= 2:
                tau1, tau2, _ = kn.law_of(cid, g, o, Pb, y, r)
            else:
                tau1, tau2 = 0.01 * math.sin(k * Ts), 0.01
            if level >= 4:
                u1, u2 = kn.command_from_torque(A, tau1, tau2)
                if level >= 5:
                    cmd[k, 0], cmd[k, 1] = u1 * iunit, u2 * iunit
                x, _, _ = kn.advance(P, A, S, x, u1, u2, substeps, Ts)
            else:
                x = kn.integrate_period(P, x, tau1, tau2, tau1, tau2, 0, substeps, Ts)
            if level >= 6 and kn.check(x, 20.0, 500.0) != 0:
                return k
        return n_steps

    return run


def _core(cid: int):
    """Row 7: one lane of the core's own lanes kernel (episode loop over ``kernels.period``)."""
    kernel = lanes_kernel(cid)
    status, t_end = np.zeros(1, dtype=np.int64), np.zeros(1)

    gens: dict[int, List] = {}

    def run(P, Pb, g, o, A, ref, x0, gp, gt, n_steps, substeps, Ts, err, cmd):
        if id(gp) not in gens:
            gens.clear()
            gens[id(gp)], gens[id(gt)] = List([gp]), List([gt])
        kernel(0, 1, P[None], Pb[None], g[None], o, A[None], ref, x0[None], gens[id(gp)],
               gens[id(gt)], n_steps, substeps, Ts, 20.0, 500.0, err[None], cmd[None],
               np.empty((1, 1, NFULL)), False, status, t_end)

    return run


def profile(controller: str, artefacts: str = "paper", repeats: int = 9, T: float = 20.0) -> dict:
    """Median ns per period of each cumulative stage (see the module docstring)."""
    inp = _batch_inputs(controller, 1, T, artefacts)
    sim = inp.sim
    n = sim.n_steps
    gp, gt, _ = streams(0)
    err, cmd = np.empty((n + 1, 3)), np.empty((n, 2))
    ref = np.array(inp.ref)
    args = (inp.plants[0], inp.beliefs, inp.gains_si[0], inp.options, inp.artefacts, ref, inp.x0,
            gp, gt, n, sim.substeps, sim.Ts, err, cmd)
    loops = [_loop(inp.controller.cid, level) for level in range(1, len(STAGES))]
    loops.append(_core(inp.controller.cid))
    for run in loops:
        run(*args)  # compile
    times: list[list[float]] = [[] for _ in loops]
    for _ in range(repeats):
        for run, ts in zip(loops, times):
            t0 = time.perf_counter()
            run(*args)
            ts.append(time.perf_counter() - t0)
    medians = [statistics.median(ts) / n * 1e9 for ts in times]
    return {"controller": controller, "artefacts": artefacts, "substeps": sim.substeps,
            "repeats": repeats, "T": T, "ns_per_period": dict(zip(STAGES, medians))}


def format_markdown(rows: list[dict]) -> str:
    """One table per controller: cumulative ns per period and the stage's share."""
    out = []
    for row in rows:
        out.append(f"### {row['controller']}, artefacts {row['artefacts']}, {row['substeps']} substeps "
                   f"(medians of {row['repeats']})\n")
        out.append("| stage | ns per period (cumulative) | added by the stage |")
        out.append("| --- | --- | --- |")
        prev = 0.0
        for name, value in row["ns_per_period"].items():
            out.append(f"| {name} | {value:.0f} | {value - prev:+.0f} |")
            prev = value
        out.append("")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="*", default=["pd", "sli", "c4"])
    parser.add_argument("--profile", default="paper", help="artefact profile (default: paper)")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--out", type=Path, help="also write the table (Markdown) and FILE.json")
    a = parser.parse_args()
    rows = [profile(c, a.profile, a.repeats) for c in a.controllers]
    text = format_markdown(rows)
    print(text)
    if a.out is not None:
        prov = provenance(command="python -m capri_gym.bench.period_profile " + " ".join(a.controllers),
                          trajectory=1, gains="paper:1 (each controller's trajectory-1 table gains)",
                          seed=0, artefacts=a.profile)
        a.out.write_text(f"# Where a control period's time goes\n\n{text}\n```json\n"
                         f"{json.dumps(prov, indent=2, default=str)}\n```\n")
        a.out.with_suffix(".json").write_text(json.dumps({"rows": rows, "provenance": prov}, indent=2,
                                                         default=str))


if __name__ == "__main__":
    main()
