"""The layers hold (issue 33): no import cycle in src/, imports flow one way as docs/layout.md says, and
no test imports another test.

Every import counts, those inside functions and ``if TYPE_CHECKING:`` blocks too: a hidden import is
still a dependency, and a cycle through one breaks as soon as someone moves it to the top. Relative
imports are resolved, and ``from pkg import name`` where ``name`` is a submodule imports the submodule.
Implicit parent-package imports (``import a.b.c`` runs ``a/__init__`` first) are not edges, or every
package whose ``__init__`` re-exports a submodule would be a cycle with it.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
PACKAGE = "clothfling"
LAYOUT = ROOT / "docs" / "layout.md"
FLOW_PREFIX = "Data flows one way:"


@dataclass(frozen=True)
class Edge:
    """``src`` imports ``dst`` at ``path``:``line``."""

    src: str
    dst: str
    path: Path
    line: int

    def __str__(self) -> str:
        return f"{self.src} -> {self.dst} ({self.path.relative_to(ROOT)}:{self.line})"


def modules(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name -> file of every module under ``root/package`` (a package is its __init__)."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported_names(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    """Absolute dotted names ``node`` imports, ``from a import b`` giving ``a.b`` (a module or not)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        parts = module.split(".") if is_package else module.split(".")[:-1]
        parts = parts[: len(parts) - node.level + 1]
        base = ".".join(parts + ([node.module] if node.module else []))
    return [base, *(f"{base}.{alias.name}" for alias in node.names)]


def owner(name: str, known: dict[str, Path]) -> str | None:
    """The known module ``name`` is or lies in (``a.b.f`` -> ``a.b``), None outside them."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_edges(files: dict[str, Path], known: dict[str, Path]) -> list[Edge]:
    """Every import edge from a module of ``files`` to a module of ``known``, one per module imported."""
    edges = []
    for module, path in files.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            names = imported_names(node, module, is_package)
            if isinstance(node, ast.ImportFrom):  # ``from a import b``: a.b if it is a module, else a
                subs = [n for n in names[1:] if n in known]
                names = subs + ([names[0]] if len(subs) < len(names) - 1 else [])
            targets = {owner(n, known) for n in names} - {None, module}
            edges += [Edge(module, t, path, node.lineno) for t in sorted(targets)]
    return edges


def src_graph() -> tuple[nx.DiGraph, list[Edge]]:
    known = modules(SRC, PACKAGE)
    edges = import_edges(known, known)
    graph = nx.DiGraph()
    graph.add_nodes_from(known)
    graph.add_edges_from((e.src, e.dst) for e in edges)
    return graph, edges


def top(module: str) -> str | None:
    """The top-level package or module of ``module`` (``clothfling.sim.base``: ``sim``); None: the root."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def flow_layers(text: str) -> list[list[str]]:
    """The layers of the layout page's flow line, ``a, b → c → d.``, lowest first."""
    lines = [line for line in text.splitlines() if line.startswith(FLOW_PREFIX)]
    assert len(lines) == 1, f"docs/layout.md needs exactly one line starting {FLOW_PREFIX!r}"
    flow = lines[0].removeprefix(FLOW_PREFIX).strip().rstrip(".")
    return [[name.strip() for name in layer.split(",")] for layer in flow.split("→")]


def layout_entries(text: str) -> list[str]:
    """Names of the src/clothfling/ entries of the layout page's first code block, in their order."""
    block = re.search(r"```\n(.*?)\n```", text, flags=re.S).group(1).splitlines()
    start = block.index(f"src/{PACKAGE}/") + 1
    entries = []
    for line in block[start:]:
        if not line.startswith(" "):
            break
        if not line.startswith("   "):  # two spaces: an entry; deeper: its description goes on
            entries.append(line.split()[0].removesuffix("/").removesuffix(".py"))
    return entries


def real_tops() -> set[str]:
    return {t for t in map(top, modules(SRC, PACKAGE)) if t is not None}


def shortest_cycle(graph: nx.DiGraph, nodes: set[str]) -> list[tuple[str, str]]:
    """The fewest edges that lead from one of ``nodes`` (a strongly connected set) back to itself."""
    sub = graph.subgraph(nodes)
    paths = [nx.shortest_path(sub, v, u) + [v] for u, v in sub.edges]
    best = min(paths, key=len)
    return list(zip(best[:-1], best[1:], strict=True))


def test_no_import_cycle_in_src():
    graph, edges = src_graph()
    at = {}
    for e in edges:
        at.setdefault((e.src, e.dst), e)
    cycles = [c for c in nx.strongly_connected_components(graph) if len(c) > 1]
    shown = ["\n".join(f"  {at[pair]}" for pair in shortest_cycle(graph, c)) for c in cycles]
    assert not cycles, "import cycles in src/ (move what both need below them):\n" + "\n\n".join(shown)


def test_layout_page_names_every_package_once():
    text = LAYOUT.read_text()
    flow = [name for layer in flow_layers(text) for name in layer]
    entries = layout_entries(text)
    real = real_tops()
    for what, names in (("flow line", flow), ("layout block", entries)):
        assert len(names) == len(set(names)), f"docs/layout.md's {what} names one twice: {names}"
        assert set(names) == real, (
            f"docs/layout.md's {what} misses {sorted(real - set(names))} and names "
            f"{sorted(set(names) - real)}, which src/{PACKAGE}/ does not hold"
        )


def test_layout_block_lists_the_layers_in_flow_order():
    text = LAYOUT.read_text()
    layer = {name: i for i, names in enumerate(flow_layers(text)) for name in names}
    entries = layout_entries(text)
    ranks = [layer.get(name, -1) for name in entries]
    assert ranks == sorted(ranks), f"docs/layout.md's block is not in flow order: {entries}"


def test_imports_flow_one_way_as_the_layout_page_says():
    layer = {name: i for i, names in enumerate(flow_layers(LAYOUT.read_text())) for name in names}
    _, edges = src_graph()
    wrong = []
    for e in edges:
        a, b = top(e.src), top(e.dst)
        if b is None:
            wrong.append(f"  {e}: imports the package root, which only re-exports")
        elif a is not None and a != b and layer[b] >= layer[a]:
            wrong.append(
                f"  {e}: {a} (layer {layer[a]}) may import only layers before it, not {b} ({layer[b]})"
            )
    assert not wrong, "imports against docs/layout.md's flow line:\n" + "\n".join(wrong)


def test_no_test_module_imports_another():
    tests = ROOT / "tests"
    stems = {p.stem for p in tests.rglob("test_*.py")} | {"conftest"}
    wrong = []
    for path in sorted(tests.rglob("test_*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for name in imported_names(node, path.stem, False):
                    if stems & set(name.split(".")):
                        wrong.append(f"  {path.relative_to(ROOT)}:{node.lineno} imports {name}")
    assert not wrong, (
        "test modules importing test modules (move the helper into tests/support/):\n" + "\n".join(wrong)
    )


def test_the_walk_sees_hidden_relative_and_submodule_imports(tmp_path):
    pkg = tmp_path / "p"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "def f():\n    from p.sub import b\n",
        "sub/__init__.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..a import f\n",
        "sub/b.py": "from .. import c\nimport os\n",
        "c.py": "from p.sub import b as _b, __name__ as _n\n",
    }
    for name, code in files.items():
        (pkg / name).write_text(code)
    known = modules(tmp_path, "p")
    got = {(e.src, e.dst, e.line) for e in import_edges(known, known)}
    assert got == {
        ("p.a", "p.sub.b", 2),  # inside a function; b is a submodule
        ("p.sub", "p.a", 3),  # under TYPE_CHECKING, relative
        ("p.sub.b", "p.c", 1),  # ``from .. import c``: the module c, not the package
        ("p.c", "p.sub.b", 1),
        ("p.c", "p.sub", 1),  # ``__name__`` is no submodule: the package itself
    }


def test_the_readmes_flow_line_is_the_layout_pages():
    """The README shows the same flow line, so the front page cannot drift from the tested one."""
    readme = (ROOT / "README.md").read_text()
    assert flow_layers(readme) == flow_layers(LAYOUT.read_text())
