"""From resolved parameters to connected FMU instances: any number of components and their connections.

Everything is checked before a step is taken: every connection against the
FMUs' variables (an output to an input of the same type, or of a type the
scenario asks to convert to, :data:`orchestrator.fmu.types.CONVERSIONS`; the
same unit where both declare one), every input fed at most once, every input
of flexcosim's own models fed, and, for ``gauss-seidel``, no algebraic loop
(:mod:`orchestrator.cosim.graph`). An input of another tool's FMU that no
connection feeds keeps its start value (:attr:`System.unconnected`).

Opening follows FMI's state machine on every path: a failure closes the
instances opened so far as :meth:`FmuInstance.close` allows, and stays the
error reported; a clean-up error after it is logged as such.
"""
import dataclasses
import re

from ..fmu.build import build_all
from ..fmu.bundle import built_model
from . import graph
from ..fmu.description import unit_of
from ..fmu.types import CONVERSIONS_TEXT, converter
from .instance import FmuError, FmuInstance, close_quietly
from .unpacked import remove_dead_unpacked
from ..errors import ScenarioError


@dataclasses.dataclass(frozen=True)
class Link:
    """One connection, resolved: ``source.output -> target.input``, ``delay`` source steps late.

    ``origin`` is where the scenario declares it, ``connections[i]``; None for an input taken by name.
    ``convert``: the scenario allows a conversion between the two ends' types (``convert = true``).
    """

    source: str
    output: str
    target: str
    input: str
    delay: int = 0
    origin: str | None = dataclasses.field(default=None, compare=False)
    convert: bool = False

    def __str__(self):
        late = f" (delay_steps = {self.delay})" if self.delay else ""
        converted = " (convert = true)" if self.convert else ""
        return f"{self.source}.{self.output} -> {self.target}.{self.input}{late}{converted}"


@dataclasses.dataclass
class System:
    """Initialised FMU instances, their connections, and the order of a Gauss-Seidel pass.

    Attributes
    ----------
    instances : dict
        Component name -> :class:`FmuInstance`, in the order of the scenario.
    links : list of Link
    feedthrough : dict
        Component name -> {output: frozenset of the inputs it depends on directly}.
    order : list of str
        The components along direct-feedthrough connections (:func:`orchestrator.cosim.graph.order`).
    unconnected : dict
        ``"component.input"`` -> its start value, for every input that no connection feeds.
    """

    instances: dict
    links: list
    feedthrough: dict
    order: list
    unconnected: dict = dataclasses.field(default_factory=dict)

    @property
    def plant(self):
        return self.instances.get("plant")

    @property
    def controller(self):
        return self.instances.get("controller")

    def instance(self, name):
        return self.instances[name]

    def close(self):
        """Close every instance, the others too when one fails; then raise the first failure.

        Raises
        ------
        FmuError
            The first instance's failure to terminate or be freed.
        """
        failures = []
        for inst in self.instances.values():
            try:
                inst.close()
            except FmuError as error:
                failures.append(error)
        if failures:
            raise failures[0]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:  # the failure in the block is the one reported
            close_quietly(self.instances.values())


def fmu_files(scenario, fmu_dir):
    """The .fmu of each component, building flexcosim's own models if they are missing or stale.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario; each component's ``fmu`` is a model name or a path to a ``.fmu`` file.
    fmu_dir : path-like
        Where flexcosim's own models are built (the FMI 3 ones in its ``fmi3`` subfolder);
        the models the components name are built there if missing or stale (a ``.fmu`` file is taken as it is).

    Returns
    -------
    dict
        Component name -> :class:`pathlib.Path` of its FMU file.

    Raises
    ------
    ScenarioError
        A component's FMU file does not exist (e.g. an unknown model name or a wrong path).
    BuildError
        Building flexcosim's own models failed (from :func:`orchestrator.fmu.build.build_all`).
    """
    models = [c.fmu for _, c in scenario.components if not c.fmu.endswith(".fmu")]
    if models:  # only the models it names: each costs a digest of its sources, and a build if stale
        build_all(scenario.model_dir(fmu_dir), fmi=scenario.fmi_version, models=models)
    paths = {}
    for name in scenario.names:
        paths[name] = scenario.fmu_path(name, fmu_dir)
        if not paths[name].is_file():
            raise ScenarioError([f"{scenario.source}: {name}.fmu: FMU file not found: {paths[name]}"])
    return paths


def feedthrough(instance):
    """Which inputs each output of an FMU depends on directly, from its model description.

    Parameters
    ----------
    instance : FmuInstance

    Returns
    -------
    dict
        Output name -> frozenset of input names. An output without ``dependencies``
        depends on every input (the FMI rule).
    """
    inputs = frozenset(instance.names("input"))
    out = {}
    for unknown in instance.description.outputs:
        deps = unknown.dependencies
        out[unknown.variable.name] = inputs if deps is None else frozenset(v.name for v in deps) & inputs
    return out


def _default_delay(scenario, source):
    return scenario.delay_steps if source == "controller" else 0


def links(scenario, instances):
    """The scenario's connections as :class:`Link` s: by name where it gives none, whole components expanded.

    Parameters
    ----------
    scenario : Scenario
        Its ``connections`` (none: every input from the output of its name) and ``delay_steps``.
    instances : dict
        Component name -> :class:`FmuInstance`, whose variables the connections name.

    Returns
    -------
    list of Link

    Raises
    ------
    ScenarioError
        A connection of whole components that connects nothing, or (without connections) an
        input that outputs of two components could feed.
    """
    where, problems, out = f"{scenario.source}: connections", [], []
    if not scenario.connections:
        for target, inst in instances.items():
            for name in inst.names("input"):
                sources = [s for s, other in instances.items() if s != target and name in other.names("output")]
                if len(sources) > 1:
                    problems.append(f"{where}: {target}.{name} could take the output {name} of "
                                    f"{' or '.join(sources)}: say which in connections")
                out += [Link(s, name, target, name, _default_delay(scenario, s)) for s in sources[:1]]
    for i, c in enumerate(scenario.connections):
        delay = _default_delay(scenario, c.source) if c.delay_steps is None else c.delay_steps
        if c.output is not None:
            out.append(Link(c.source, c.output, c.target, c.input, delay, f"connections[{i}]", c.convert))
            continue
        outputs = set(instances[c.source].names("output"))
        named = [n for n in instances[c.target].names("input") if n in outputs]
        if not named:
            problems.append(f"{where}[{i}]: {c}: no input of {c.target} has the name of an output of {c.source}")
        out += [Link(c.source, n, c.target, n, delay, f"connections[{i}]", c.convert) for n in named]
    if problems:
        raise ScenarioError(problems)
    return out


def _required_inputs(resolved, name, inst):
    """The inputs of a component that must be connected.

    Every input of flexcosim's own models (registered, or an ``.fmu`` that is their build), which
    have no meaningful default, unless its law says which it reads: a registered law may define
    ``used_inputs(P)`` (the PI-PBC that estimates its velocities reads only the angles, and its
    rate inputs may stay unconnected). None of another tool's FMU, whose inputs keep their start values.
    """
    model = resolved.component(name).model
    if model is None:
        return inst.names("input") if built_model(inst.path) else []
    used = getattr(model.equations, "used_inputs", None)
    if used is None:
        return inst.names("input")
    return [n for n in inst.names("input") if n in used(resolved.component(name).get(model.equations.Parameters))]


def _described(inst, variable):
    """``name.variable``'s type as its FMU declares it, with its kind where that differs: ``Integer (Int32)``."""
    declared, kind = inst.variables[variable].type, inst.kinds[variable].name
    return declared if declared == kind else f"{declared} ({kind})"


def _type_problem(link, instances):
    """What is wrong with the types of a connection's ends, or None."""
    (source, kind_from), (target, kind_to) = [(instances[n], instances[n].kinds[v]) for n, v in
                                              ((link.source, link.output), (link.target, link.input))]
    if kind_from is kind_to:
        return None
    types = (f"{link.source}.{link.output} is {_described(source, link.output)} and {link.target}.{link.input} "
             f"is {_described(target, link.input)}")
    if converter(kind_from, kind_to) is None:
        return f"{types}, and no conversion between them is offered (convert = true converts {CONVERSIONS_TEXT})"
    if not link.convert:
        return f"{types}; connect variables of one type, or ask for the conversion with convert = true"
    return None


def _check_links(resolved, instances, links):
    scenario = resolved.scenario
    problems = []
    for link in links:
        where = f"{scenario.source}: {link.origin or 'connections (by name)'}"
        ends = ((link.source, link.output, "output"), (link.target, link.input, "input"))
        for name, variable, causality in ends:
            inst = instances[name]
            if variable not in inst.variables:
                problems.append(f"{where}: {link}: {name}.{variable}: {inst.path.name} has no such variable")
            elif inst.variables[variable].causality != causality:
                problems.append(f"{where}: {link}: {name}.{variable} is {inst.variables[variable].causality}, "
                                f"not an {causality}")
        if any(f"{link}:" in p for p in problems):
            continue
        problem = _type_problem(link, instances)
        if problem:
            problems.append(f"{where}: {link}: {problem}")
            continue
        units = [unit_of(instances[n].variables[v]) for n, v, _ in ends]
        if all(units) and units[0] != units[1]:
            problems.append(f"{where}: {link}: the units differ, {units[0]!r} and {units[1]!r}")
    targets = [(link.target, link.input) for link in links]
    unconnected = {}
    for name, inst in instances.items():
        required = _required_inputs(resolved, name, inst)
        for variable in inst.names("input"):
            count = targets.count((name, variable))
            if count > 1 or (count == 0 and variable in required):
                what = "is not connected" if count == 0 else f"is connected {count} times"
                problems.append(f"{scenario.source}: {name} input {variable!r} {what}")
            elif count == 0:
                start = inst.start(variable)
                unconnected[f"{name}.{variable}"] = start.hex() if isinstance(start, bytes) else start
    if problems:
        raise ScenarioError(problems)
    return unconnected


def _order(scenario, links, feed):
    """The Gauss-Seidel order; ScenarioError naming each algebraic loop that ``gauss-seidel`` cannot run."""
    edges = [(link.source, link.target) for link in links if not link.delay and feed[link.source][link.output]]
    order, cycles = graph.order(scenario.names, edges)
    if cycles and scenario.algorithm == "gauss-seidel":
        raise ScenarioError([f"{scenario.source}: connections: algebraic loop {' -> '.join(cycle)}: each of these "
                             f"components has an output that depends directly on its inputs and feeds the next "
                             f"without a delay; give one connection in the loop delay_steps >= 1, or use "
                             f"master.algorithm = \"jacobi\"" for cycle in cycles])
    return order


def _check_foreign_parameters(resolved, instances):
    """A foreign FMU's parameters against its model description (registered models are resolved already)."""
    scenario, problems = resolved.scenario, []
    for role, inst in instances.items():
        component = resolved.component(role)
        if component.model is not None:
            continue
        for name, value in component.values.items():
            try:
                inst.check_value(name, value)
                if inst.variables[name].causality != "parameter":
                    problems.append(f"{scenario.source}: {role}.parameters.{name}: is an "
                                    f"{inst.variables[name].causality}, not a parameter")
            except FmuError as error:
                problems.append(f"{scenario.source}: {role}.parameters.{name}: {error}")
    if problems:
        raise ScenarioError(problems)


def connect(resolved, instances, feed):
    """The connections of a system, checked, and its Gauss-Seidel order.

    Parameters
    ----------
    resolved : Resolved
    instances : dict
        Component name -> an instance (its variables; nothing is called on it).
    feed : dict
        Component name -> {output: the inputs it depends on directly} (:func:`feedthrough`).

    Returns
    -------
    links : list of Link
    order : list of str
    unconnected : dict
        ``"component.input"`` -> its start value, for each input of another tool's FMU that no
        connection feeds (:attr:`System.unconnected`).

    Raises
    ------
    ScenarioError
        A foreign FMU's parameter that it does not declare, a connection that does not fit,
        an input of flexcosim's models not connected, one connected twice, or an algebraic loop.
    """
    resolved_links = links(resolved.scenario, instances)
    _check_foreign_parameters(resolved, instances)
    unconnected = _check_links(resolved, instances, resolved_links)
    return resolved_links, _order(resolved.scenario, resolved_links, feed), unconnected


def declared_set_point(controller):
    """q* = (q_ref1, q_ref2) from a controller FMU's start values, or None if it declares none.

    Parameters
    ----------
    controller : FmuInstance or None
        The controller instance, whose model description is read (no FMI call is made).

    Returns
    -------
    list of float or None
        ``[q_ref1, q_ref2]`` [rad], the start values of the controller's
        variables of these names; None if it lacks either of them, or there is no controller.
    """
    names = ("q_ref1", "q_ref2")
    if controller is None or not all(n in controller.variables for n in names):
        return None
    return [float(controller.variables[n].start) for n in names]


def open_system(resolved, fmu_dir="build/fmus", paths=None):
    """Instantiate, check, connect and initialise the scenario's FMUs.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved (:func:`orchestrator.cosim.resolve.resolve`).
    fmu_dir : path-like
        Where flexcosim's own models are (built there if missing or stale).
    paths : dict, optional
        Component name -> the ``.fmu`` file to load, instead of :func:`fmu_files` (a sweep
        worker's own copies, :mod:`orchestrator.execution.worker`); ``fmu_dir`` is then unused.

    Returns
    -------
    System
        Initialised instances; use it as a context manager to free them.

    Raises
    ------
    ScenarioError
        An unknown model, a missing FMU file, a foreign FMU's parameter that
        it does not declare, a connection that does not fit, or an algebraic loop.
    FmuError
        An FMU that cannot be loaded or initialised.

    Notes
    -----
    Connections default to outputs-to-inputs by name; an input is fed at most once, and every
    input of flexcosim's own models exactly once. The FMUs are instantiated only after the
    scenario's own checks, and closed again on any error, that error staying the one raised.
    """
    scenario = resolved.scenario
    remove_dead_unpacked()  # what killed runs could not clean up
    paths = fmu_files(scenario, fmu_dir) if paths is None else paths
    instances = {}
    try:
        for role in scenario.names:
            instances[role] = FmuInstance(paths[role], role)
        feed = {name: feedthrough(inst) for name, inst in instances.items()}
        resolved_links, order, unconnected = connect(resolved, instances, feed)
        for role in scenario.names:
            try:
                instances[role].initialize(resolved.component(role).values, scenario.start_time)
            except FmuError as error:
                if resolved.component(role).model is not None:
                    raise
                # a foreign FMU checks its own parameters: point at the scenario keys that set them
                given = resolved.component(role).values
                named = [n for n in given if re.search(rf"\b{re.escape(n)}\b", str(error))]
                keys = ", ".join(f"{role}.parameters.{n}" for n in named or given) or "its defaults"
                raise ScenarioError([f"{scenario.source}: {role}.fmu: {paths[role].name} refused the parameters "
                                     f"({keys}): {error}"]) from None
    except BaseException:
        close_quietly(instances.values())
        raise
    return System(instances, resolved_links, feed, order, unconnected)
