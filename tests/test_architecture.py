"""The layout's contracts (docs/dev/ARCHITECTURE.md), read from the source without importing it.

Every ``import`` of every ``vista_mani`` module counts, at module level and inside functions alike:

* no import cycle among ``vista_mani`` modules;
* layers point one way: ``envs`` imports nothing from ``agents``, ``eval``, ``offline`` or the CLI;
  ``agents`` nothing from ``eval``, ``offline`` or the CLI; ``eval`` nothing from ``offline`` or the
  CLI; ``offline`` not the CLI; ``paths`` nothing at all;
* runtime agents see only the public action and preset types of ``envs``;
* no module over 600 lines, at most 15 modules directly in ``envs/``;
* package files are located through :mod:`vista_mani.paths` only (no ``parents[N]`` / ``__file__``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "vista_mani"
MAX_LINES = 600
MAX_ENVS_MODULES = 15

# layer -> the layers it must never import
FORBIDDEN = {
    "vista_mani.paths": ("vista_mani",),
    "vista_mani.envs": (
        "vista_mani.agents",
        "vista_mani.eval",
        "vista_mani.offline",
        "vista_mani.cli",
    ),
    "vista_mani.agents": ("vista_mani.eval", "vista_mani.offline", "vista_mani.cli"),
    "vista_mani.eval": ("vista_mani.offline", "vista_mani.cli"),
    "vista_mani.offline": ("vista_mani.cli",),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def imports_of(name: str) -> list[tuple[str, int]]:
    """(imported vista_mani module, line) for every import statement in module ``name``.

    ``from pkg import sub`` counts as an import of ``pkg.sub`` when that is a module, so that a
    package's ``__init__`` is not blamed for its submodules' imports.
    """
    path = MODULES[name]
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("vista_mani")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("vista_mani"):
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append((sub if sub in MODULES else target, node.lineno))
    return [(m, line) for m, line in out if m != name]


GRAPH = {name: imports_of(name) for name in MODULES}


def test_every_import_resolves_to_a_module():
    missing = [
        f"{MODULES[n].relative_to(PKG.parent)}:{line} imports {m}"
        for n, edges in GRAPH.items()
        for m, line in edges
        if m not in MODULES
    ]
    assert not missing, "\n".join(missing)


def _cycles() -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w, _ in GRAPH.get(v, ()):
            if w not in MODULES:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in MODULES:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles():
    cycles = _cycles()
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def _in(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layers_import_one_way(layer):
    bad = [
        f"{MODULES[n].relative_to(PKG.parent)}:{line} imports {m}"
        for n, edges in GRAPH.items()
        if _in(n, layer)
        for m, line in edges
        if any(_in(m, f) for f in FORBIDDEN[layer])
    ]
    assert not bad, f"{layer} must not import {FORBIDDEN[layer]}:\n" + "\n".join(bad)


# the public observation/action types: the only parts of envs a runtime agent may import
AGENT_VISIBLE_ENVS = ("vista_mani.envs.actions", "vista_mani.envs.presets")


def test_agents_see_only_public_action_and_preset_types():
    bad = [
        f"{MODULES[n].relative_to(PKG.parent)}:{line} imports {m}"
        for n, edges in GRAPH.items()
        if _in(n, "vista_mani.agents")
        for m, line in edges
        if _in(m, "vista_mani.envs") and m not in AGENT_VISIBLE_ENVS
    ]
    assert not bad, f"agents may import only {AGENT_VISIBLE_ENVS} from envs:\n" + "\n".join(bad)


def test_module_sizes():
    long = {
        str(p.relative_to(PKG.parent)): n
        for p in MODULES.values()
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines: {long}"
    flat = sorted(p.name for p in (PKG / "envs").glob("*.py"))
    assert len(flat) <= MAX_ENVS_MODULES, f"{len(flat)} modules directly in envs/: {flat}"


def test_package_paths_come_from_paths_module():
    bad = [
        str(p.relative_to(PKG.parent))
        for name, p in MODULES.items()
        if name != "vista_mani.paths"
        and ("__file__" in p.read_text() or "parents[" in p.read_text())
    ]
    assert not bad, f"locate package files through vista_mani.paths, not __file__: {bad}"


# packages that are used without being imported by name (imageio's mp4 writer plugin)
PLUGIN_DEPENDENCIES = {"imageio-ffmpeg"}


def _normalise(dist: str) -> str:
    return dist.lower().replace("_", "-").replace(".", "-")


def test_dependencies_match_imports():
    """pyproject declares every third-party package vista_mani imports, and nothing it does not use."""
    import importlib.metadata
    import re
    import sys

    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]
    declared = {
        _normalise(re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0]) for d in project["dependencies"]
    }
    top_level: set[str] = set()
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                top_level |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                top_level.add(node.module.split(".")[0])
    third_party = sorted(m for m in top_level - set(sys.stdlib_module_names) if m != "vista_mani")
    owners = importlib.metadata.packages_distributions()
    used = set()
    undeclared = []
    for module in third_party:
        dists = {_normalise(d) for d in owners.get(module, [module])}
        used |= dists
        if not dists & declared:
            undeclared.append(f"{module} (from {sorted(dists)})")
    assert not undeclared, f"imported but not in pyproject dependencies: {undeclared}"
    unused = sorted(declared - used - PLUGIN_DEPENDENCIES)
    assert not unused, f"declared in pyproject but never imported by vista_mani: {unused}"
