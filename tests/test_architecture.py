"""The package structure: one-way dependencies, no import cycles, a light package face."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from capri_gym.sources import PACKAGES, ROOT, module_imports, package_modules

MODULES = package_modules()


def _imports(module: str, path: Path, top_level_only: bool) -> set[str]:
    """Package modules that ``module`` imports (module level, or anywhere but TYPE_CHECKING)."""
    return module_imports(module, path, top_level_only, MODULES)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _graph(top_level_only: bool) -> dict[str, set[str]]:
    return {m: _imports(m, p, top_level_only) for m, p in MODULES.items()}


def _without_package_inits(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Edges into a package's ``__init__`` from its own submodules are re-exports, not cycles."""
    return {m: {t for t in targets if not (t in _packages() and m.startswith(t + "."))}
            for m, targets in graph.items()}


def _packages() -> set[str]:
    return {m for m, p in MODULES.items() if p.name == "__init__.py"}


def test_the_walk_sees_known_edges():
    graph = _graph(top_level_only=True)
    assert "capri_gym.sim.core" in graph["capri_gym.sim.batch"]
    assert "capri_gym.controllers.dispatch" in graph["capri_gym.sim.kernels"]
    assert "capri_gym.controllers.registry" in graph["capri_gym.controllers.dispatch"]
    assert "capri_gym.controllers" in graph["tuning.tune"]


@pytest.mark.parametrize("top_level_only", [True, False], ids=["module level", "with function-level"])
def test_no_import_cycle(top_level_only):
    """No cycle among module-level imports, nor one hidden by an import inside a function."""
    assert _cycles(_without_package_inits(_graph(top_level_only))) == []


def test_capri_gym_never_imports_tuning():
    graph = _graph(top_level_only=False)
    offenders = {m: sorted(t for t in targets if t.split(".")[0] == "tuning")
                 for m, targets in graph.items() if m.split(".")[0] == "capri_gym"}
    assert {m: t for m, t in offenders.items() if t} == {}


def _python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_import_capri_gym_model_loads_no_gymnasium():
    out = _python("import sys, capri_gym.model\n"
                  "print(sorted(m for m in ('gymnasium', 'optuna', 'tuning', 'capri_gym.sim') "
                  "if m in sys.modules))")
    assert out == "[]"


@pytest.mark.parametrize("order", ["capri_gym first", "gymnasium first"])
def test_env_is_registered_after_import_in_either_order(order):
    imports = "import capri_gym\nimport gymnasium" if order == "capri_gym first" else \
        "import gymnasium\nimport capri_gym"
    out = _python(f"{imports}\nprint(gymnasium.spec('capri_gym/CapriArm-v0').id)")
    assert out == "capri_gym/CapriArm-v0"


# The floors inside capri_gym, lowest first: a module imports its own floor or lower ones only.
# ``capri_gym`` itself (the package face: version, lazy names, env registration) is above all.
CAPRI_GYM_FLOORS = (
    ("config", "_jit", "_numba_cache", "_tuples", "provenance", "sources", "metrics", "seed_stats"),
    ("model",),
    ("trajectories", "feasibility"),
    ("artefacts", "controllers"),
    ("sim",),
    ("scenario", "rollout"),
    ("env", "reproduce"),
    ("rl",),
    ("bench", "commands", "cli"),
)
# The floors of tuning: the library (its engine below the runs), then the experiments on top.
TUNING_FLOORS = (
    ("space", "storage", "aggregation", "intervals", "evaluator", "objective", "poles", "restarts", "config",
     "report", "transfer", "trainset"),
    ("engine",),
    ("tune", "summary"),
    ("tune_set",),
    ("launch",),
    ("commands",),
    ("experiments",),
)


def _floor(module: str) -> tuple[str, int] | None:
    parts = module.split(".")
    floors = {"capri_gym": CAPRI_GYM_FLOORS, "tuning": TUNING_FLOORS}[parts[0]]
    if len(parts) == 1:
        return (parts[0], len(floors))  # the package face
    return next(((parts[0], i) for i, names in enumerate(floors) if parts[1] in names), None)


def test_every_module_has_a_floor():
    assert [m for m in MODULES if _floor(m) is None] == []


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_go_down_the_floors(package):
    """No module imports a floor above its own (function-level imports included)."""
    graph = _graph(top_level_only=False)
    upward = []
    for m, targets in graph.items():
        if m.split(".")[0] != package or m == package:
            continue
        here = _floor(m)
        for t in targets:
            there = _floor(t)
            if t != package and there[0] == here[0] and there[1] > here[1]:
                upward.append(f"{m} (floor {here[1]}) imports {t} (floor {there[1]})")
    assert upward == []


def _run_time_names(path: Path) -> list[str]:
    """What a file reaches at run time without an import statement: dotted ``tuning.`` module
    names in string constants (``importlib.import_module``, ``python -m``) and command lines
    (list or tuple literals) that start with ``tune``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = {id(n.value) for n in ast.walk(tree)
                  if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
    names = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.List, ast.Tuple)) and node.elts and \
                isinstance(node.elts[0], ast.Constant) and node.elts[0].value == "tune":
            names.append("tune")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            names += [w for w in node.value.replace("=", " ").replace(":", " ").split()
                      if w.startswith("tuning.")]
    return names


# Run-time edges from capri_gym to tuning that are declared, each with its reason.
RUN_TIME_EDGES = {
    # The bench's tune row measures the ``tune`` command end to end as a user runs it, through
    # ``capri``'s plugin group (capri_gym.commands), so capri_gym imports nothing of tuning.
    "capri_gym/bench/suite.py": ["tune"],
}


def test_capri_gym_reaches_tuning_at_run_time_only_where_declared():
    """Besides imports, capri_gym names tuning's modules or runs its ``tune`` command only where
    :data:`RUN_TIME_EDGES` says why (a ``main(["tune", ...])`` or ``import_module("tuning...")``
    is an edge the import graph does not see)."""
    found = {str(p.relative_to(ROOT)): names for m, p in MODULES.items()
             if m.split(".")[0] == "capri_gym" and (names := _run_time_names(p))}
    assert found == RUN_TIME_EDGES


def test_the_run_time_scan_sees_a_subprocess_tune(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text('"""Docs may say tuning.engine."""\nimport subprocess\n'
                     'subprocess.run(["tune", "--controller", "sli"], check=True)\n'
                     'help = "a tune run\'s best.json, in results/tuning"\n'
                     'import importlib\nimportlib.import_module("tuning.engine")\n')
    assert _run_time_names(probe) == ["tune", "tuning.engine"]
