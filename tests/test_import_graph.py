"""The package's import graph has no cycle, type-checking-only imports included: read from every module's AST, so a
panel that imported the app back (even under `if TYPE_CHECKING:`) fails here. Its packages keep their layers: no
package imports one above it (docs/architecture's order)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from smm_studio import REPO_ROOT

PACKAGE = "smm_studio"


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its file (function bodies and `TYPE_CHECKING` blocks
    included). `from a.b import c` counts as importing `a.b.c` when that is a module, else `a.b`; a module does
    not count as importing the packages above it (their `__init__` runs first, but that is Python's order, not
    a dependency of the module)."""
    paths = sorted((root / package).rglob("*.py"))
    modules = {module_name(p, root): p for p in paths}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the module's package, one level up per extra dot
                    anchor = name.split(".")[: len(name.split(".")) - node.level + is_package]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    edges.add(sub if sub in modules else base)
        graph[name] = {e for e in edges if e in modules and e != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a list of modules (first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)) is not None:
            return cycle
    return None


def test_smm_studio_has_no_import_cycle():
    graph = import_graph(REPO_ROOT, PACKAGE)
    assert "smm_studio.studio.app" in graph and "smm_studio.studio.monitor" in graph["smm_studio.studio.app"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


# Lowest first; a package imports only packages of lower layers. `runs` is storage that `fmax` writes through, so
# it sits below it; making a run (`launch`) and exporting a policy (`export`) are orchestration above both.
# `smm_studio` is the package root (it re-exports the API), so modules import `smm_studio.common`, not the root.
LAYERS = (
    {"common", "files", "metrics"},
    {"envs"},
    {"targets"},
    {"sketch", "runs", "plots", "render"},
    {"fmax"},
    {"launch", "export"},
    {"api"},
    {"sweeps"},
    {"studio"},
    {"cli"},
    {"__main__", "smm_studio"},
)


def package_of(module: str) -> str:
    """The top-level unit under the package: `smm_studio.fmax.sac` -> `fmax`, `smm_studio` -> `smm_studio`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import of a package by one of the same or a higher layer, as `module -> module`."""
    rank = {name: i for i, layer in enumerate(LAYERS) for name in layer}
    return sorted(f"{m} -> {e}" for m, edges in graph.items() for e in edges
                  if package_of(m) != package_of(e) and rank[package_of(e)] >= rank[package_of(m)])


def test_every_package_has_a_layer_and_imports_only_lower_ones():
    graph = import_graph(REPO_ROOT, PACKAGE)
    packages = {package_of(m) for m in graph}
    assert packages == set().union(*LAYERS), "give each new package its layer in LAYERS"
    assert upward_imports(graph) == []


def test_an_import_of_a_higher_layer_is_caught():
    graph = {"smm_studio.runs.store": {"smm_studio.fmax.config"}, "smm_studio.fmax.trainer": {"smm_studio.runs.store"},
             "smm_studio.sweeps.spec": {"smm_studio"}}
    assert upward_imports(graph) == ["smm_studio.runs.store -> smm_studio.fmax.config",
                                     "smm_studio.sweeps.spec -> smm_studio"]


def test_no_panel_imports_the_app():
    graph = import_graph(REPO_ROOT, PACKAGE)
    importers = {m for m, edges in graph.items()
                 if "smm_studio.studio.app" in edges and m.startswith("smm_studio.studio")}
    assert importers == {"smm_studio.studio"}  # the package's entry points; panels get a StudioContext instead


def test_a_type_checking_import_back_is_a_cycle(tmp_path):
    pkg = tmp_path / "demo"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "app.py").write_text("from demo.sub.panel import Panel\n")
    (pkg / "sub" / "panel.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..app import App\nclass Panel: ...\n")
    graph = import_graph(tmp_path, "demo")
    assert graph["demo.sub.panel"] == {"demo.app"}
    assert find_cycle(graph) == ["demo.app", "demo.sub.panel", "demo.app"]
    (pkg / "sub" / "panel.py").write_text("class Panel: ...\n")
    assert find_cycle(import_graph(tmp_path, "demo")) is None


def test_the_cli_parses_without_importing_torch():
    # Every command builds the whole parser first; torch's import (2-3 s) belongs only to the commands that train.
    code = ("import sys; from smm_studio.cli import build_parser; "
            "build_parser().parse_args(['train', '--divergence', 'fkl']); print('torch' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
