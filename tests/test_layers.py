"""Imports point down the layers only, and the subpackages import each other without cycles (docs/design.md,
"Layers").

The import graph is read from the source with ``ast``, not by importing: every ``import``/``from`` statement
anywhere in a module (inside functions too: a lazy import is still a dependency), relative imports resolved,
plus the ``"llmforage.x.y:Name"`` strings the registries import by name.  ``python tests/test_layers.py``
prints the graph between subpackages.
"""

from __future__ import annotations

import ast
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "llmforage"

#: Bottom to top; a subpackage may import its own layer's others (tuning <-> experiments) and any below.
#: ``envs`` sits right above ``decisions``: it may import config, world, engine and decisions only, and
#: policies (a learned one) and training above may import it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("config",),
    ("world",),
    ("engine",),
    ("decisions",),
    ("envs",),
    ("llm",),
    ("policies",),
    ("tuning", "experiments"),
    ("viz",),
    ("testing",),
    ("cli",),
)
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}

#: Known upward imports, by importing module and the layer it reaches; each says why it is still there.
#: An entry that no longer matches any import fails ``test_known_exceptions_are_still_needed``: delete it.
KNOWN_UPWARD: dict[tuple[str, str], str] = {}

_REGISTRY_STRING = re.compile(r"^(llmforage(?:\.[A-Za-z_][A-Za-z0-9_]*)+)(?::[A-Za-z_][A-Za-z0-9_]*)?$")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> Iterator[str]:
    """Every llmforage module ``path`` imports, statically or through a registry string."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target
            # ``from llmforage import viz`` imports the subpackage, not just a name
            yield from (f"{target}.{alias.name}" for alias in node.names if target == "llmforage")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            match = _REGISTRY_STRING.match(node.value)
            if match:
                yield match.group(1)


def layer_of(module: str) -> str | None:
    """The subpackage (or top-level module such as ``cli``) ``module`` belongs to; None for the root."""
    parts = module.split(".")
    if parts[0] != "llmforage" or len(parts) < 2:
        return None
    return parts[1]


def module_edges() -> dict[str, set[str]]:
    """llmforage module -> the subpackages it imports (other than its own)."""
    edges: dict[str, set[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = module_name(path)
        own = layer_of(name)
        targets = {layer_of(m) for m in imported_modules(path) if m.split(".")[0] == "llmforage"}
        edges[name] = {
            t
            for t in targets
            if t is not None and t != own and ((PACKAGE / t).is_dir() or (PACKAGE / f"{t}.py").exists())
        }
    return edges


def layer_graph(exempt: bool = False) -> dict[str, set[str]]:
    """Subpackage -> the subpackages it imports; with ``exempt``, the KNOWN_UPWARD edges left out."""
    graph: dict[str, set[str]] = {}
    for module, targets in module_edges().items():
        own = layer_of(module)
        if own is None:
            continue
        kept = {t for t in targets if not (exempt and (module, t) in KNOWN_UPWARD)}
        graph.setdefault(own, set()).update(kept)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle's nodes (strongly connected components of more than one node), by Tarjan's algorithm."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_every_subpackage_has_a_layer():
    names = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    names |= {p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}
    assert names - set(RANK) == set(), "add the new subpackage to LAYERS (and to docs/design.md)"


def test_no_layer_imports_a_higher_one():
    upward = sorted(
        f"{module} imports {target} ({LAYERS[RANK[target]]} above {LAYERS[RANK[layer_of(module)]]})"
        for module, targets in module_edges().items()
        if layer_of(module) is not None
        for target in targets
        if RANK[target] > RANK[layer_of(module)] and (module, target) not in KNOWN_UPWARD
    )
    assert upward == []


def test_no_cycles_between_subpackages():
    assert cycles(layer_graph(exempt=True)) == []


def test_known_exceptions_are_still_needed():
    edges = module_edges()
    stale = [f"{m} -> {t}" for (m, t) in KNOWN_UPWARD if t not in edges.get(m, set())]
    assert stale == [], "these upward imports are gone: delete them from KNOWN_UPWARD"


def test_the_checker_sees_upward_and_circular_imports():
    """The checks above can fail: a made-up graph with an upward edge and a cycle is caught."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert layer_of("llmforage.viz.report") == "viz" and layer_of("llmforage") is None


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from llmforage.viz.plots import boxplot_comparison", "llmforage.viz.plots"),
        ("def f():\n    from ..viz import plots", "llmforage.viz"),
        ("import llmforage.cli", "llmforage.cli"),
        ("from llmforage import cli", "llmforage.cli"),
        ('ENTRY = "llmforage.policies.cpfa:CPFAPolicy"', "llmforage.policies.cpfa"),
    ],
)
def test_imports_are_found_in_every_form(tmp_path, monkeypatch, source, expected):
    package = tmp_path / "llmforage"
    (package / "experiments").mkdir(parents=True)
    path = package / "experiments" / "demo.py"
    path.write_text(source + "\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", package)
    assert expected in set(imported_modules(path))


if __name__ == "__main__":
    graph = layer_graph()
    for layer in sorted(graph, key=lambda n: RANK.get(n, -1)):
        print(f"{layer:12s} -> {', '.join(sorted(graph[layer], key=lambda n: RANK.get(n, -1))) or '-'}")
    print("cycles (all edges):", cycles(graph) or "none")
    print("cycles (without KNOWN_UPWARD):", cycles(layer_graph(exempt=True)) or "none")
