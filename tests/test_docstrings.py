"""The library API has numpydoc docstrings, as python-control checks its own.

For each public function of the API modules: a docstring; a ``Parameters``
section naming every parameter; ``Returns`` (or ``Yields``) when it returns a
value; ``Raises`` when its body raises.
"""
import ast
import importlib
import inspect
import re
import textwrap

import pytest

API_MODULES = [
    "orchestrator.api", "orchestrator.registry",
    "orchestrator.cosim.scenario", "orchestrator.cosim.resolve", "orchestrator.cosim.system",
    "orchestrator.cosim.instance", "orchestrator.cosim.master", "orchestrator.cosim.results",
    "orchestrator.cosim.unpacked", "orchestrator.cosim.access", "orchestrator.cosim.columns", "orchestrator.fmu.types",
    "orchestrator.fmu.build", "orchestrator.fmu.bundle", "orchestrator.fmu.catalog", "orchestrator.fmu.binary",
    "orchestrator.analysis.sampled_data", "orchestrator.analysis.sampled_loop", "orchestrator.analysis.linearization",
    "orchestrator.analysis.reference", "orchestrator.analysis.loop",
    "orchestrator.cosim.runs", "orchestrator.cosim.metrics", "orchestrator.fmu.description", "orchestrator.storage",
    "orchestrator.execution.runspecs", "orchestrator.execution.execute", "orchestrator.execution.executors",
    "orchestrator.execution.worker", "orchestrator.execution.engines", "orchestrator.execution.batch_worker",
    "orchestrator.execution.agreement",
    "orchestrator.batch.schedule", "orchestrator.batch.kernel", "orchestrator.batch.records", "orchestrator.batch.streams",
    "orchestrator.batch.metrics", "orchestrator.batch.runs", "orchestrator.batch.support",
    "orchestrator.studies.sweeps", "orchestrator.studies.folders", "orchestrator.studies.step_study",
    "orchestrator.studies.paper", "orchestrator.studies.hardware", "orchestrator.studies.sampling",
    "orchestrator.studies.montecarlo", "orchestrator.studies.statistics",
    "orchestrator.presentation.figures", "orchestrator.presentation.report", "orchestrator.presentation.result_plot",
    "orchestrator.interop.sources",
    "orchestrator.interop.export", "orchestrator.interop.crosscheck", "orchestrator.interop.osp_run",
    "fmus.sensor.encoder",
]


def _public_functions(module):
    for name, obj in vars(module).items():
        if not name.startswith("_") and inspect.isfunction(obj) and obj.__module__ == module.__name__:
            yield name, obj


def _own_statements(node):
    """The statements of a function body, not descending into nested functions or classes."""
    todo = list(node.body)
    while todo:
        child = todo.pop()
        yield child
        if not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            todo.extend(ast.iter_child_nodes(child))


def _sections(doc):
    return set(re.findall(r"^\s*(\w+)\n\s*-{3,}\s*$", doc, flags=re.M))


def problems_of(function):
    doc = inspect.getdoc(function)
    if not doc:
        return ["no docstring"]
    node = ast.parse(textwrap.dedent(inspect.getsource(function))).body[0]
    sections, found = _sections(doc), []
    params = [p for p in inspect.signature(function).parameters if p not in ("self", "cls")]
    if params:
        if "Parameters" not in sections:
            found.append("no Parameters section")
        else:
            block = doc.split("Parameters", 1)[1]
            found += [f"parameter {p!r} undocumented" for p in params
                      if not re.search(rf"^\s*(\w+\s*,\s*)*\**{p}\b(\s*,\s*\w+)*\s*(:|$)", block, flags=re.M)]
    statements = list(_own_statements(node))
    if any(isinstance(s, ast.Return) and s.value is not None and not (
            isinstance(s.value, ast.Constant) and s.value.value is None) for s in statements):
        if not sections & {"Returns", "Yields"}:
            found.append("no Returns section")
    if any(isinstance(s, (ast.Yield, ast.YieldFrom)) for s in statements) and "Yields" not in sections:
        found.append("no Yields section")
    if any(isinstance(s, ast.Raise) for s in statements) and "Raises" not in sections:
        found.append("no Raises section")
    return found


@pytest.mark.parametrize("module_name", API_MODULES)
def test_public_functions_have_numpydoc_docstrings(module_name):
    module = importlib.import_module(module_name)
    bad = {name: problems for name, fn in _public_functions(module) if (problems := problems_of(fn))}
    assert not bad, f"{module_name}: {bad}"


def test_the_check_catches_what_it_should():
    def undocumented(a, b):
        if a:
            raise ValueError(b)
        return a

    def documented(a, b):
        """Do it.

        Parameters
        ----------
        a, b : int

        Returns
        -------
        int

        Raises
        ------
        ValueError
        """
        if a:
            raise ValueError(b)
        return a

    assert problems_of(undocumented) == ["no docstring"]
    assert problems_of(documented) == []
    documented.__doc__ = documented.__doc__.replace("a, b : int", "a : int")
    assert problems_of(documented) == ["parameter 'b' undocumented"]
