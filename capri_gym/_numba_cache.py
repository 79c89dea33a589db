"""Where numba caches the compiled kernels: a folder keyed by the kernels' own sources.

numba's on-disk cache only checks the source file of the function it compiles, but our
kernels inline functions from other files (the core inlines the laws, the stages and the
dynamics) and code that overloads generate at compile time (the law dispatch from the
registry, the written-out tuple code of :mod:`capri_gym._tuples`). Editing ``laws.py`` would
leave a stale cached core. Keying the cache folder on a hash of every file that compiled code
is made from (a cached kernel, a numba overload, or the registry the dispatch reads) makes any
such edit start a fresh cache.
``CAPRI_GYM_NUMBA_CACHE`` overrides the parent folder (default: the user's cache folder); an
unwritable folder falls back to a temporary one with a warning.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

_ROOT = Path(__file__).resolve().parent


GENERATOR_INPUTS = ("controllers/registry.py",)
"""Plain Python files whose contents the code generators read (the ids and laws of the
dispatch), relative to the package."""


def kernel_sources() -> list[Path]:
    """Every source file of the package that compiled code is made from: a cached numba kernel
    (``cache=True``, or the options of :mod:`capri_gym._jit`), a numba overload
    (``numba.extending``: its code is generated when a kernel is compiled) or one of
    :data:`GENERATOR_INPUTS`."""
    def made_from(p: Path) -> bool:
        text = p.read_text(encoding="utf-8")
        return "cache=True" in text or "capri_gym._jit" in text or "numba.extending" in text or \
            p.relative_to(_ROOT).as_posix() in GENERATOR_INPUTS

    return sorted(p for p in _ROOT.rglob("*.py") if made_from(p))


def cache_dir() -> Path:
    """The cache folder for the current kernel sources."""
    digest = hashlib.sha256()
    for path in kernel_sources():
        digest.update(path.relative_to(_ROOT).as_posix().encode())
        digest.update(path.read_bytes())
    base = os.environ.get("CAPRI_GYM_NUMBA_CACHE")
    if base is None:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "capri-gym", "numba")
    return Path(base) / digest.hexdigest()[:16]


def _writable(path: Path) -> str | None:
    """``None`` when ``path`` can be created and written to, else why not."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir` (before any kernel module is imported).

    When that folder cannot be written (say ``CAPRI_GYM_NUMBA_CACHE`` names a read-only
    directory), one warning says so and the kernels are cached in a temporary folder for
    this process only: they compile in every new process, but nothing fails.
    """
    import numba

    path = cache_dir()
    why = _writable(path)
    if why is not None:
        fallback = Path(tempfile.mkdtemp(prefix="capri-gym-numba-"))
        warnings.warn(f"numba cache folder {str(path)!r} is not writable ({why}); compiled kernels "
                      f"are cached in {fallback} for this process only (set CAPRI_GYM_NUMBA_CACHE to a "
                      "writable folder to keep them)", RuntimeWarning, stacklevel=2)
        path = fallback
    numba.config.CACHE_DIR = str(path)
    return path


KERNEL_FILES = {"scalar": "*run_lanes*.nbi", "exact": "*run_tiles*.nbi", "fast": "*run_tiles*.nbi"}
"""The cache index files of each core's episode kernels (the lane-vector core's two trig modes
share theirs)."""


def is_cold(core: str = "scalar") -> bool:
    """Whether the cache folder holds no compiled episode kernel of ``core`` yet (a key of
    :data:`KERNEL_FILES`): the first run of this version of the kernels compiles them (10-20 s
    per kernel on 2 cores)."""
    import numba

    folder = Path(numba.config.CACHE_DIR or cache_dir())
    return not any(folder.rglob(KERNEL_FILES[core]))
