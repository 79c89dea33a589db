"""Where numba caches the compiled kernels: a folder keyed by the kernels' own sources.

numba's on-disk cache only checks the source file of the function it compiles, but our
kernels inline functions from other files (the core inlines the laws, the stages and the
dynamics). Editing ``laws.py`` would leave a stale cached core. Keying the cache folder on
a hash of every file holding compiled kernels makes any edit start a fresh cache.
``CAPRI_GYM_NUMBA_CACHE`` overrides the parent folder (default: the user's cache folder).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent


def kernel_sources() -> list[Path]:
    """Every source file of the package that defines a cached numba kernel."""
    return sorted(p for p in _ROOT.rglob("*.py") if "cache=True" in p.read_text(encoding="utf-8"))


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


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir` (before any kernel module is imported)."""
    import numba

    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    numba.config.CACHE_DIR = str(path)
    return path
