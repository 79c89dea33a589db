"""The code digest that keys the caches: what it covers, and that an edit changes it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from capri_gym import sources
from capri_gym._numba_cache import kernel_sources
from capri_gym.sources import PACKAGES, ROOT, code_digest, import_closure, package_modules
from tuning.experiments.studies.cells import CELL_CODE


def _copy_sources(dest: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, dest / package, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_a_cells_closure_holds_every_compiled_kernel_source():
    closure = set(import_closure(CELL_CODE))
    missing = [str(p.relative_to(ROOT)) for p in kernel_sources() if _module(p) not in closure]
    # the env's lane step and its compiled noise streams: a cell never runs the env
    assert missing == ["capri_gym/artefacts/pcg64.py", "capri_gym/env/lanes.py"]
    assert {"tuning.engine", "tuning.objective", "capri_gym.metrics", "capri_gym.scenario"} <= closure
    # Reports and plots do not compute a cell: editing them keeps the cache.
    assert not {m for m in closure if m.startswith(("tuning.experiments.studies.answers",
                                                     "tuning.experiments.studies.figures"))}


def test_an_unknown_module_is_named():
    with pytest.raises(ValueError, match="tuning.nowhere"):
        import_closure(["tuning.nowhere"])


def test_editing_a_kernel_source_changes_the_digest_and_a_report_does_not(tmp_path):
    root = _copy_sources(tmp_path)
    before = code_digest(CELL_CODE, root=root)
    assert before == code_digest(CELL_CODE)  # the same files give the same digest anywhere
    (root / "tuning/experiments/studies/figures.py").write_text("# a plot's edit\n", encoding="utf-8")
    assert code_digest(CELL_CODE, root=root) == before
    kernels = root / "capri_gym/sim/kernels.py"
    kernels.write_text(kernels.read_text(encoding="utf-8") + "\n# an edit\n", encoding="utf-8")
    sources._digest.cache_clear()  # the digest is computed once per process
    assert code_digest(CELL_CODE, root=root) != before


def test_every_module_a_cell_runs_is_in_its_closure():
    """Run a cell in a fresh process and compare the project modules it loaded with the static
    closure (a lazy import the closure missed would leave a code path out of the cache key)."""
    code = (
        "import json, sys\n"
        "from tuning.experiments.studies.cells import CellTask, run_cell\n"
        "from tuning.experiments.studies.spec import Retune\n"
        "task = CellTask({'artefacts': 'ideal', 'trajectory': 1, 'sim.T': 0.2}, 'pd', 'paper:1', (0,),\n"
        "                Retune(trials=2, batch_size=2, seeds=1), (0,), None, 'probe')\n"
        "run_cell(task)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('capri_gym', 'tuning'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1])) & set(package_modules())
    assert sorted(loaded - set(import_closure(CELL_CODE))) == []
