"""The package's layers: no import cycle between subpackages, and no import from a lower layer up.

Every ``import`` / ``from ... import`` of every module counts, at module level or inside a
function (a lazy import is still a dependency). A unit is ``hsr_curate.X`` for each top-level
subpackage or module ``X``; ``hsr_curate/__init__.py`` (the version) is the base.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import hsr_curate

ROOT = Path(hsr_curate.__file__).parent

#: lowest first; a unit may import its own layer and the layers below it, never one above.
LAYERS: tuple[tuple[str, ...], ...] = (
    # base utilities: no domain knowledge
    ("__init__", "errors", "config", "console", "fsutil", "cache", "text"),
    # LeRobot I/O
    ("data",),
    # datasets in, datasets out: frame samplers / weights files, the embedded MuJoCo benchmark
    ("export", "sim"),
    # frame encoders and their latents (VAE core, behaviour / frame encoders, top-k order)
    ("latent",),
    # shard jobs and engines running the encoders and the text embedder
    ("scale",),
    # policies and training (the skills' confidence trains a policy, so train sits below skills)
    ("train",),
    ("skills",),
    ("plan",),
    ("retrieve",),
    # artifacts of the stages above, read back and combined
    ("report", "publish", "bench"),
    # the Typer verbs, then the app that discovers them
    ("verbs",),
    ("cli", "__main__"),
)
# Not visible to ``ast`` and deliberately so: ``sim.policy.load_policy`` dispatches on policy.json's
# ``type`` to "hsr_curate.train...:load_checkpoint" strings (a plugin registry read by importlib),
# so the benchmark runs any trainer's checkpoint without importing train itself.


def _unit(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "hsr_curate":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, root: Path = ROOT) -> list[tuple[str, int]]:
    """(imported module, line) of every import in ``path``, relative ones resolved."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            if module == "hsr_curate":  # from hsr_curate import x: x is a unit, or the base
                found += [
                    (f"hsr_curate.{a.name}" if _is_unit(a.name, root) else "hsr_curate", node.lineno)
                    for a in node.names
                ]
            else:
                found.append((module, node.lineno))
    return found


def _is_unit(name: str, root: Path = ROOT) -> bool:
    return (root / name).is_dir() or (root / f"{name}.py").is_file()


def unit_graph(root: Path = ROOT) -> dict[tuple[str, str], list[str]]:
    """(importing unit, imported unit) -> where ("path:line"), for every cross-unit import."""
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for path in sorted(root.rglob("*.py")):
        src = _unit(_module_name(path, root))
        for module, line in _imports(path, root):
            dst = _unit(module)
            if dst is not None and dst != src:
                edges[(src, dst)].append(f"{path.relative_to(root.parent)}:{line}")
    return dict(edges)


def cycles(edges) -> list[list[str]]:
    """Strongly connected components with more than one unit (Tarjan), each sorted."""
    graph: dict[str, set[str]] = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def upward(edges) -> list[str]:
    """Every import from a layer into a higher one, with where it is."""
    layer = {u: i for i, units in enumerate(LAYERS) for u in units}
    return [
        f"{a} (layer {layer[a]}) imports {b} (layer {layer[b]}): {', '.join(where)}"
        for (a, b), where in sorted(edges.items())
        if layer[b] > layer[a]
    ]


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)) for p in ROOT.rglob("*.py")}
    placed = [u for layer in LAYERS for u in layer]
    assert len(placed) == len(set(placed)), "a unit is in two layers"
    assert units <= set(placed), f"give these a layer in LAYERS: {sorted(units - set(placed))}"


def test_no_import_cycle_between_subpackages():
    edges = unit_graph()
    found = cycles(edges)
    detail = [f"{a} -> {b}: {edges[(a, b)]}" for comp in found for a in comp for b in comp if (a, b) in edges]
    assert not found, f"import cycles {found}:\n" + "\n".join(detail)


def test_no_upward_import():
    assert not (bad := upward(unit_graph())), "\n".join(bad)


def test_the_checks_see_lazy_and_relative_imports(tmp_path):
    """The checks can fail: a function-level and a relative import that close a cycle upward."""
    pkg = tmp_path / "hsr_curate"
    (pkg / "data").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "data" / "__init__.py").write_text("def f():\n    from ..retrieve import x\n")
    (pkg / "retrieve.py").write_text("import hsr_curate.data.labels\n")
    edges = unit_graph(pkg)
    assert set(edges) == {("data", "retrieve"), ("retrieve", "data")}
    assert cycles(edges) == [["data", "retrieve"]]
    assert upward(edges) == ["data (layer 1) imports retrieve (layer 8): hsr_curate/data/__init__.py:2"]
