"""The numba cache folder follows every kernel source, so a stale compiled core cannot run."""

import numba

import capri_gym  # noqa: F401  (configures the cache on import)
from capri_gym import _numba_cache


def test_cache_folder_is_keyed_on_all_kernel_sources():
    names = {p.name for p in _numba_cache.kernel_sources()}
    assert {"laws.py", "dynamics.py", "stages.py", "core.py"} <= names
    # what the compiled code is generated from: the dispatch's overload, its registry, the tuples
    assert {"dispatch.py", "registry.py", "_tuples.py"} <= names
    assert numba.config.CACHE_DIR == str(_numba_cache.cache_dir())


def test_editing_a_kernel_source_changes_the_folder(tmp_path, monkeypatch):
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    laws = root / "sub" / "laws.py"
    laws.write_text("@njit(cache=True)\ndef f(): return 1\n")
    monkeypatch.setattr(_numba_cache, "_ROOT", root)
    monkeypatch.setenv("CAPRI_GYM_NUMBA_CACHE", str(tmp_path / "cache"))
    before = _numba_cache.cache_dir()
    laws.write_text("@njit(cache=True)\ndef f(): return 2\n")
    after = _numba_cache.cache_dir()
    assert before != after and before.parent == after.parent == tmp_path / "cache"


def test_an_unwritable_cache_folder_warns_once_and_falls_back(tmp_path):
    """Issue 13 item 11: CAPRI_GYM_NUMBA_CACHE on a read-only place is a warning, not a traceback."""
    import os
    import subprocess
    import sys

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    env = {**os.environ, "CAPRI_GYM_NUMBA_CACHE": str(blocker / "cache")}
    code = "import numba, capri_gym; print(numba.config.CACHE_DIR)"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and done.stderr.count("is not writable") == 1
    assert str(blocker) in done.stderr and "capri-gym-numba-" in done.stdout


def test_a_cold_cache_is_told_apart_from_a_warm_one(tmp_path, monkeypatch):
    """Issue 13 item 13: the first run can say that it compiles."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    assert _numba_cache.is_cold()
    sub = tmp_path / "sim_abc"
    sub.mkdir()
    (sub / "core._make_lanes_kernel.locals.run_lanes-153.py311.nbi").write_bytes(b"")
    assert not _numba_cache.is_cold()
    assert _numba_cache.is_cold("fast") and _numba_cache.is_cold("exact")  # the lane kernels are not
    (sub / "tiles._make_tile_kernel.locals.run_tiles-248.py311.nbi").write_bytes(b"")
    assert not _numba_cache.is_cold("fast") and not _numba_cache.is_cold("exact")


def test_simulate_says_it_compiles_on_a_cold_cache(capsys, monkeypatch):
    from capri_gym.cli import main

    monkeypatch.setattr(_numba_cache, "is_cold", lambda core="scalar": True)
    assert main(["simulate", "--controller", "pd", "--T", "1", "--json"]) == 0
    captured = capsys.readouterr()
    assert "compiling the simulation kernels (first run only" in captured.err
    assert captured.out.startswith("{")  # the JSON on stdout stays clean
