"""The simulation's bits, pinned: digests of every controller's traces on every core and noise.

The spec's reference numbers check the physics to a tolerance; these digests check that a
refactoring changed nothing at all. Each case runs 4 lanes of 2 s (trajectory 1, the paper's
gains scaled by fixed factors, seeds 0-3) and hashes the tracking errors, current commands,
stop codes and stop times (SHA-256 of their bytes). The committed values are in
``tests/data/regression_digests.json``.

A change that is meant to change results regenerates them (``python
tests/test_regression_digests.py --write``) and says in its commit message what changed and
why; any other change must leave them as they are. The scalar core on both artefact profiles
is the default tier; the lane cores (on the paper profile) and Philox noise, a kernel variant
each to compile, are ``slow``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

DIGESTS = Path(__file__).parent / "data" / "regression_digests.json"
CONTROLLERS = ("pd", "sli", "spb", "c1", "c2", "c3", "c4")
VARIANTS = {("scalar", "pcg64"): CONTROLLERS, ("exact", "pcg64"): CONTROLLERS, ("fast", "pcg64"): CONTROLLERS,
            ("exact", "philox"): ("sli", "c4"), ("fast", "philox"): ("sli", "c4")}
"""Core and noise -> the controllers pinned on them (Philox: two, as each is a kernel to compile)."""
PROFILES = ("paper", "ideal")
LANE_PROFILES = ("paper",)
"""The lane cores run the paper profile only: a profile's on/off stages are compile-time
constants of a lane kernel, so every profile is another kernel to compile (the scalar core
runs both)."""


def digest(controller: str, artefacts: str, core: str, noise: str) -> str:
    """SHA-256 (first 16 hex digits) of one case's traces."""
    from capri_gym import Scenario
    from capri_gym.sim import SimConfig

    scenario = Scenario(artefacts=artefacts, sim=SimConfig(T=2.0), trajectory=1)
    paper = scenario.controller(controller).spec.paper_values(1)
    gains = paper * np.array([[1.0], [0.9], [1.1], [1.2]])
    inputs = scenario.lane_inputs(controller, gains, np.arange(4, dtype=np.int64), None, False)
    res = inputs.run(False, core, noise)
    h = hashlib.sha256()
    for a in (res.err, res.cmd, res.status, res.t_end):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _key(controller: str, artefacts: str, core: str, noise: str) -> str:
    return f"{controller}/{artefacts}/{core}/{noise}"


def _cases() -> list:
    cases = []
    for (core, noise), controllers in VARIANTS.items():
        marks = () if core == "scalar" else (pytest.mark.slow,)
        for artefacts in PROFILES if core == "scalar" else LANE_PROFILES:
            for c in controllers:
                cases.append(pytest.param(c, artefacts, core, noise, marks=marks,
                                          id=_key(c, artefacts, core, noise)))
    return cases


@pytest.mark.parametrize(("controller", "artefacts", "core", "noise"), _cases())
def test_the_traces_are_the_committed_bits(controller, artefacts, core, noise):
    committed = json.loads(DIGESTS.read_text())
    assert digest(controller, artefacts, core, noise) == committed[_key(controller, artefacts, core, noise)]
    if (core, noise) == ("exact", "pcg64"):  # the exact lane core is the scalar core's bits
        assert committed[_key(controller, artefacts, "exact", noise)] == \
            committed[_key(controller, artefacts, "scalar", noise)]


if __name__ == "__main__":  # python tests/test_regression_digests.py --write
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_regression_digests.py --write  (only for a change meant to "
                 "change results)")
    out = {}
    for (core, noise), controllers in VARIANTS.items():
        for artefacts in PROFILES if core == "scalar" else LANE_PROFILES:
            for c in controllers:
                out[_key(c, artefacts, core, noise)] = digest(c, artefacts, core, noise)
                print(_key(c, artefacts, core, noise), out[_key(c, artefacts, core, noise)], flush=True)
    DIGESTS.parent.mkdir(exist_ok=True)
    DIGESTS.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
