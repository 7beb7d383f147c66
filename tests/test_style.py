"""The repository is ruff clean and the core stays pure."""

import ast
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# the test extra installs ruff beside this interpreter: found there even when the venv's
# bin/ is not on PATH (pytest started as venv/bin/pytest)
RUFF = shutil.which("ruff", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("ruff")


@pytest.mark.skipif(RUFF is None, reason="ruff is installed by the test extra")
def test_ruff_is_clean():
    out = subprocess.run([RUFF, "check", "qlambda", "jobs", "tests"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_core_imports_neither_ray_mlflow_nor_hydra():
    for path in (ROOT / "qlambda").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                assert top not in {"ray", "mlflow", "hydra", "omegaconf"}, f"{path} imports {name}"


# --- the edge's import graph: wings, no cycles, at most five levels -------------------------
ENTRIES = ("jobs.sweep", "jobs.table1", "jobs.nightly", "jobs.bench", "jobs.bench_sweep",
           "jobs.bench_compile", "jobs.bench_load")
MAX_LEVELS = 5  # jobs modules on the longest chain from an entry module down to the core


def jobs_import_graph() -> dict[str, set[str]]:
    """Module -> the jobs modules it imports (at run time: `if TYPE_CHECKING:` blocks aside),
    read with ast from jobs/."""
    modules = {}
    for path in (ROOT / "jobs").rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text())
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and "TYPE_CHECKING" in ast.unparse(node.test)
                       for stmt in node.body for n in ast.walk(stmt)}
        found = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                found |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules
                          else node.module for a in node.names}
        graph[name] = {m for m in found if m in modules and m not in (name, "jobs")}
    return graph


def test_the_jobs_import_graph_has_no_cycle():
    graph, state, path = jobs_import_graph(), {}, []

    def visit(module: str) -> None:
        state[module] = "open"
        path.append(module)
        for dep in sorted(graph[module]):
            if state.get(dep) == "open":
                cycle = path[path.index(dep):] + [dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        path.pop()
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module)


def test_the_entry_modules_are_at_most_five_levels_above_the_core():
    graph = jobs_import_graph()
    longest: dict[str, list[str]] = {}

    def chain(module: str) -> list[str]:
        if module not in longest:
            longest[module] = max(([module] + chain(d) for d in graph[module]), key=len,
                                  default=[module])
        return longest[module]

    for entry in ENTRIES:
        assert entry in graph, f"{entry} is gone: the README and the design card name it"
        deepest = chain(entry)
        assert len(deepest) <= MAX_LEVELS, (
            f"{len(deepest)} levels: " + " -> ".join(deepest) + " -> the core")


def test_the_wings_do_not_import_each_other_upwards():
    """run and report never import the entry modules or ops; ops never imports an entry."""
    for module, deps in jobs_import_graph().items():
        wing = module.split(".")[1] if module.count(".") >= 2 else None
        for dep in deps:
            assert dep not in ENTRIES, f"{module} imports the entry module {dep}"
            if wing in ("run", "report"):
                assert not dep.startswith("jobs.ops"), f"{module} imports {dep}"
            if wing == "run":
                assert not dep.startswith("jobs.report"), f"{module} imports {dep}"
