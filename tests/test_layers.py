"""The packages form layers without circles: each module imports only its own layer and those below.

The layers are declared once, in ``pyproject.toml`` (``[tool.flexcosim] layers``,
lowest first; ``a | b`` are siblings that do not import each other). Every
import counts, those inside functions too: a lazy import is a dependency all
the same. The checker is tested on graphs made up to break each rule, so that
a layering that holds is not a checker that cannot fail.
"""
import ast
from pathlib import Path

import pytest

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fmus", "orchestrator")


def declared_layers():
    """The layers of ``pyproject.toml``, lowest first: each a tuple of sibling module prefixes."""
    layers = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["flexcosim"]["layers"]
    return [tuple(part.strip() for part in layer.split("|")) for layer in layers]


def modules(root=ROOT):
    """Dotted module name -> (path, is a package) of every module of :data:`PACKAGES` under ``root``."""
    found = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return found


def _target(name, known):
    """The module of ``known`` that an imported dotted name refers to (its longest known prefix), or None."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(root=ROOT):
    """Module -> the set of modules it imports, for the modules of :func:`modules`."""
    known = modules(root)
    graph = {}
    for name, (path, is_package) in known.items():
        here = name.split(".") if is_package else name.split(".")[:-1]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges.update(_target(alias.name, known) for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = ".".join(here[:len(here) - node.level + 1] + [node.module or ""]).strip(".") \
                    if node.level else node.module
                names = [".".join(filter(None, (base, alias.name))) for alias in node.names]
                submodules = [n for n in names if n in known]
                edges.update(submodules or [_target(base, known)])
        graph[name] = edges - {None, name}
    return graph


def layer_of(module, layers):
    """``(index, sibling)`` of the layer a module belongs to (its longest matching prefix), or None.

    A sibling ``a`` holds ``a`` and its submodules; ``a$`` holds ``a`` alone (a package above its own modules).
    """
    best = None
    for index, siblings in enumerate(layers):
        for sibling in siblings:
            exact = sibling.endswith("$")
            if module == sibling.rstrip("$") or (not exact and module.startswith(sibling + ".")):
                if best is None or len(sibling) > len(best[1]):
                    best = (index, sibling)
    return best


def upward_imports(graph, layers):
    """``(importer, imported)`` of each import into a higher layer, into a sibling, or of a module in no layer."""
    bad = []
    for importer, imported in sorted((a, b) for a, targets in graph.items() for b in targets):
        here, there = layer_of(importer, layers), layer_of(imported, layers)
        if here is None or there is None or there[0] > here[0] or (there[0] == here[0] and there[1] != here[1]):
            bad.append((importer, imported))
    return bad


def circles(graph):
    """The strongly connected components of more than one module (each import circle once), sorted."""
    index, low, stack, on_stack, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_every_import_runs_down_the_declared_layers():
    assert upward_imports(import_graph(), declared_layers()) == []


def test_no_modules_import_each_other_in_a_circle():
    assert circles(import_graph()) == []


def test_every_module_is_in_a_layer():
    layers = declared_layers()
    assert [m for m in modules() if layer_of(m, layers) is None] == []


LAYERS = [("base",), ("low",), ("left", "right"), ("top", "low$")]


@pytest.mark.parametrize("edge, why", [
    (("low.a", "top.b"), "upward"),
    (("left.a", "right.b"), "between siblings"),
    (("top.a", "elsewhere"), "into no layer"),
    (("low.a", "low"), "into a package that sits above its own modules"),
])
def test_the_checker_finds_an_import_that_breaks_the_layers(edge, why):
    graph = {"top.a": {"left.a", "base"}, "left.a": {"low.a"}, "low.a": {"base"}}  # all downward
    assert upward_imports(graph, LAYERS) == []
    graph.setdefault(edge[0], set()).add(edge[1])
    assert upward_imports(graph, LAYERS) == [edge], why


def test_the_checker_finds_a_circle_within_one_layer():
    graph = {"low.a": {"low.b"}, "low.b": {"low.c"}, "low.c": {"base"}, "base": set()}
    assert circles(graph) == []
    graph["low.c"].add("low.a")
    assert circles(graph) == [["low.a", "low.b", "low.c"]]
    assert upward_imports(graph, LAYERS) == []  # a circle inside a layer is no upward import: both checks are needed


def test_the_graph_sees_every_kind_of_import(tmp_path):
    """Absolute and relative imports, of modules and of names, at the top and inside functions."""
    files = {"fmus/__init__.py": "", "fmus/a.py": "import math\n", "orchestrator/__init__.py": "from .top import x\n",
             "orchestrator/low.py": "def f():\n    from . import mid\n",
             "orchestrator/mid.py": "from fmus import a\nimport orchestrator.low\n",
             "orchestrator/top.py": "from .mid import name\nimport fmus\n"}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    graph = import_graph(tmp_path)
    assert graph == {"fmus": set(), "fmus.a": set(), "orchestrator": {"orchestrator.top"},
                     "orchestrator.low": {"orchestrator.mid"}, "orchestrator.mid": {"fmus.a", "orchestrator.low"},
                     "orchestrator.top": {"orchestrator.mid", "fmus"}}
    assert circles(graph) == [["orchestrator.low", "orchestrator.mid"]]


def _third_party_imports(root=ROOT):
    """Top-level names of the modules that the code of :data:`PACKAGES` imports from outside itself and the stdlib."""
    import sys

    found = set()
    for path, _ in modules(root).values():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level:
                found.add(node.module.split(".")[0])
    return {name for name in found - set(PACKAGES) if name not in sys.stdlib_module_names}


def test_every_package_the_code_imports_is_a_declared_dependency():
    """``pip install -e .`` (with the extras for what is imported only where they serve) is all the set-up."""
    import importlib.metadata
    import re

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = project["dependencies"] + [r for extra in project["optional-dependencies"].values() for r in extra]
    declared = {re.split(r"[ <>=!;\[]", r, maxsplit=1)[0].lower().replace("_", "-") for r in requirements}
    distributions = importlib.metadata.packages_distributions()
    missing = {}
    for name in _third_party_imports():
        names = distributions.get(name) or [name]  # not installed here (tomli on Python 3.11): its own name
        if not {d.lower().replace("_", "-") for d in names} & declared:
            missing[name] = names
    assert not missing, f"imported, not declared in pyproject.toml: {missing}"
