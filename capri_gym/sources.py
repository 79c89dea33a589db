"""The project's own source files as data: its modules, their imports, and code digests.

A cached result is keyed by everything it depends on, code included. :func:`code_digest`
hashes the files a module can execute: its static import closure within the project
(``capri_gym`` and ``tuning``; imports inside functions included, ``TYPE_CHECKING`` blocks not),
every parent package's ``__init__`` on the way, and the versions of the numerical libraries.
Editing any of those files (a kernel, a controller, the engine) changes the digest; editing a
report or a plot does not.

The architecture test reads the same import graph (:func:`package_modules`,
:func:`module_imports`).

Examples
--------
>>> from capri_gym.sources import import_closure
>>> "capri_gym.sim.kernels" in import_closure(["capri_gym.scenario"])
True
"""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from functools import cache
from pathlib import Path

__all__ = ["ROOT", "PACKAGES", "package_modules", "module_imports", "import_closure", "code_digest"]

ROOT = Path(__file__).resolve().parent.parent
"""The folder that holds the project's packages."""

PACKAGES = ("capri_gym", "tuning")
"""The project's top-level packages."""


def package_modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of :data:`PACKAGES` under ``root``: dotted name -> file.

    A package's name maps to its ``__init__.py``.
    """
    out = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` refers to (itself or its longest package prefix)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return isinstance(test, ast.Name) and test.id == "TYPE_CHECKING" or \
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def module_imports(module: str, path: Path, top_level_only: bool,
                   modules: dict[str, Path] | None = None) -> set[str]:
    """Project modules that ``module`` (in file ``path``) imports.

    Parameters
    ----------
    module, path
        Dotted name and file of the importing module.
    top_level_only
        Only the module-level imports (what importing it runs), or also those inside functions.
    modules
        The project's modules (default :func:`package_modules`).

    Returns
    -------
    set of str
        Dotted names; ``TYPE_CHECKING`` imports are left out, ``module`` itself too.
    """
    modules = package_modules() if modules is None else modules
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_package = path.name == "__init__.py"
    found: set[str] = set()

    def visit(node: ast.AST, nested: bool) -> None:
        if _is_type_checking(node):
            return
        if isinstance(node, ast.Import):
            found.update(filter(None, (_resolve(a.name, modules) for a in node.names)))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                target = _resolve(f"{base}.{alias.name}", modules) or _resolve(base, modules)
                if target:
                    found.add(target)
        deeper = nested or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        if deeper and top_level_only:
            return
        for child in ast.iter_child_nodes(node):
            visit(child, deeper)

    for stmt in tree.body:
        visit(stmt, False)
    found.discard(module)
    return found


def import_closure(names: Iterable[str], root: Path = ROOT) -> list[str]:
    """The project modules that ``names`` can run: their imports, transitively (inside
    functions too), and every parent package on the way; sorted dotted names."""
    modules = package_modules(root)
    todo = [n for n in names]
    bad = [n for n in todo if n not in modules]
    if bad:
        raise ValueError(f"not a module of {PACKAGES} under {root}: {bad}")
    seen: set[str] = set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        todo += sorted(module_imports(m, modules[m], top_level_only=False, modules=modules))
    return sorted(seen)


@cache
def _digest(names: tuple[str, ...], root: Path) -> str:
    from capri_gym.provenance import library_versions

    modules = package_modules(root)
    h = hashlib.sha256()
    for m in import_closure(names, root):
        h.update(modules[m].relative_to(root).as_posix().encode() + b"\0")
        h.update(modules[m].read_bytes() + b"\0")
    for lib, version in sorted(library_versions().items()):
        h.update(f"{lib}={version}\0".encode())
    return h.hexdigest()


def code_digest(names: Iterable[str], root: Path = ROOT) -> str:
    """SHA-256 (hex) of the source files of :func:`import_closure` (path and bytes) and the
    numerical libraries' versions: a cache key for results computed by ``names``.

    Computed once per process for the same arguments (the sources do not change under a
    running process).
    """
    return _digest(tuple(sorted(names)), Path(root))
