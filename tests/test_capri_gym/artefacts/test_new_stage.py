"""A new sensor stage is its declaration, its compiled function and its config field.

The test adds a test-only stage to a copy of the package (a constant offset on the link-1
encoder reading: two ``A_*`` fields, one of them an on/off flag, a compiled function, one call
in the measurement, one config field and its packing), counts the files that change, and runs
the copy: with the stage off both cores give the unchanged package's bits, with it on the
measured link-1 angle is offset and the loop follows the biased measurement. The layout's
sizes, the lane kernels' flags and the noise are left to follow from the declaration.
"""

from __future__ import annotations

import filecmp
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _paths import ROOT

from capri_gym import rollout_batch
from capri_gym.artefacts import get_profile

pytestmark = pytest.mark.slow

OFFSET = 0.01
"""The test stage's encoder offset (rad)."""

# (file, anchor, text inserted after the anchor): the whole change
PATCH = (
    ("capri_gym/artefacts/stages.py",
     "A_DELAY = ARTEFACTS.field()        # computation delay in integration substeps\n",
     "A_OFS_ON = ARTEFACTS.field(flag=True)  # test-only stage: an offset on the link-1 encoder\n"
     "A_OFS = ARTEFACTS.field()          # its value (rad)\n"),
    ("capri_gym/artefacts/stages.py",
     "# ---- the per-lane stage state S: every stage's memory",
     "\n@njit(**INLINE)\ndef _encoder_offset(A, p11m):\n"
     "    return p11m + A[A_OFS] if A[A_OFS_ON] != 0.0 else p11m\n\n\n"),
    ("capri_gym/artefacts/stages.py",
     "    else:\n        p11m, p22m = p11, p22\n",
     "    p11m = _encoder_offset(A, p11m)\n"),
    ("capri_gym/artefacts/config.py",
     "    mismatch: Mismatch | None = None\n",
     "    encoder_offset_rad: float = 0.0\n"),
    ("capri_gym/artefacts/config.py",
     "        A[st.A_DELAY] = self.delay_substeps(Ts, substeps)\n",
     "        A[st.A_OFS_ON], A[st.A_OFS] = self.encoder_offset_rad != 0.0, self.encoder_offset_rad\n"),
)

RUN = """
import dataclasses, json, sys
OFFSET = float(sys.argv[1])
from capri_gym import rollout_batch
from capri_gym.artefacts import get_profile, stages
ideal = get_profile("ideal")
out = {"flags": len(stages.A_FLAGS)}
for core in ("scalar", "exact"):
    for ofs in (0.0, OFFSET):
        art = dataclasses.replace(ideal, encoder_offset_rad=ofs)
        r = rollout_batch("pd", "paper", 1, [0], T=2.0, artefacts=art, core=core).result
        out[f"{core} {ofs}"] = r.err[0].tolist()
json.dump(out, sys.stdout)
"""


def _anchor_patch(root: Path) -> None:
    for rel, anchor, text in PATCH:
        path = root / rel
        source = path.read_text(encoding="utf-8")
        assert source.count(anchor) == 1, f"anchor not found once in {rel}: {anchor!r}"
        if anchor.startswith("# ----"):  # insert before a section header
            source = source.replace(anchor, text + anchor)
        else:
            source = source.replace(anchor, anchor + text)
        path.write_text(source, encoding="utf-8")


def _changed_files(a: Path, b: Path) -> list[str]:
    changed = []
    for path in sorted(b.rglob("*.py")):
        rel = path.relative_to(b)
        if not filecmp.cmp(a / rel, path, shallow=False):
            changed.append(rel.as_posix())
    return changed


def test_a_test_only_stage_touches_two_files_and_leaves_every_other_bit_alone(tmp_path):
    copy = tmp_path / "pkg"
    shutil.copytree(ROOT / "capri_gym", copy / "capri_gym", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "configs", copy / "configs")
    _anchor_patch(copy)
    changed = _changed_files(ROOT / "capri_gym", copy / "capri_gym")
    assert changed == ["artefacts/config.py", "artefacts/stages.py"]

    env = {**os.environ, "PYTHONPATH": str(copy), "CAPRI_GYM_NUMBA_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", RUN, repr(OFFSET)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout)

    from capri_gym.artefacts import stages

    assert out["flags"] == len(stages.A_FLAGS) + 1  # the lane kernels' new compile-time flag
    here = rollout_batch("pd", "paper", 1, [0], T=2.0, artefacts=get_profile("ideal")).result.err[0]
    for core in ("scalar", "exact"):
        off, on = np.array(out[f"{core} 0.0"]), np.array(out[f"{core} {OFFSET}"])
        assert np.array_equal(off, here), core  # the stage off: the unchanged package's bits
        assert not np.array_equal(on, off)
        shift = (on - off)[-200:, 0].mean()  # e11 over the last 0.2 s
        # exact sensors otherwise: PD regulates the biased p11m, so p11 settles OFFSET below it
        assert abs(shift + OFFSET) < 0.05 * OFFSET, (core, shift)  # measured: -1.0022 OFFSET
    assert np.array_equal(np.array(out[f"scalar {OFFSET}"]), np.array(out[f"exact {OFFSET}"]))
