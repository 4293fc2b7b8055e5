"""From resolved parameters to connected FMU instances: the plant and one controller."""
import contextlib
import dataclasses
import re

from ..fmu.build import build_all
from .instance import FmuError, FmuInstance, remove_dead_unpacked
from .resolve import ROLES
from .scenario import ScenarioError


@dataclasses.dataclass
class System:
    """Two initialised FMU instances and the connections between them.

    ``links`` holds ``(from_role, from_name, to_role, to_name)`` tuples.
    """

    plant: FmuInstance
    controller: FmuInstance
    links: list

    def instance(self, role):
        return getattr(self, role)

    def close(self):
        _close(self.instance(role) for role in ROLES)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _close(instances):
    """Close every instance, the others too when one fails (so no unpacked FMU is left behind)."""
    with contextlib.ExitStack() as stack:
        for inst in instances:
            stack.callback(inst.close)


def fmu_files(scenario, fmu_dir):
    """The .fmu of each role, building flexcosim's own models if they are missing or stale.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario; each role's ``fmu`` is a model name or a path to a ``.fmu`` file.
    fmu_dir : path-like
        Where flexcosim's own models are built (the FMI 3 ones in its ``fmi3`` subfolder);
        they are built only when a role names a model rather than a ``.fmu`` file.

    Returns
    -------
    dict
        Role (``"plant"``, ``"controller"``) -> :class:`pathlib.Path` of its FMU file.

    Raises
    ------
    ScenarioError
        A role's FMU file does not exist (e.g. an unknown model name or a wrong path).
    BuildError
        Building flexcosim's own models failed (from :func:`orchestrator.fmu.build.build_all`).
    """
    if any(not getattr(scenario, r).fmu.endswith(".fmu") for r in ROLES):
        build_all(scenario.model_dir(fmu_dir), fmi=scenario.fmi_version)
    paths = {}
    for role in ROLES:
        paths[role] = scenario.fmu_path(role, fmu_dir)
        if not paths[role].is_file():
            raise ScenarioError([f"{scenario.source}: {role}.fmu: FMU file not found: {paths[role]}"])
    return paths


def _by_name(plant, controller):
    links = []
    for src, dst, src_role, dst_role in ((plant, controller, "plant", "controller"),
                                         (controller, plant, "controller", "plant")):
        outputs = set(src.names("output"))
        links += [(src_role, n, dst_role, n) for n in dst.names("input") if n in outputs]
    return links


def _check_links(scenario, instances, links):
    problems = []
    for src_role, src, dst_role, dst in links:
        for role, name, causality in ((src_role, src, "output"), (dst_role, dst, "input")):
            inst = instances[role]
            if name not in inst.variables:
                problems.append(f"{scenario.source}: connections: {role}.{name}: {inst.path.name} has no such variable")
            elif inst.variables[name].causality != causality:
                problems.append(f"{scenario.source}: connections: {role}.{name} is "
                                f"{inst.variables[name].causality}, not an {causality}")
        if src_role == dst_role:
            problems.append(f"{scenario.source}: connections: {src_role}.{src} -> {dst_role}.{dst} stays "
                            f"inside one FMU")
    targets = [(d_role, d) for _, _, d_role, d in links]
    for role in ROLES:
        for name in instances[role].names("input"):
            count = targets.count((role, name))
            if count != 1:
                what = "is not connected" if count == 0 else f"is connected {count} times"
                problems.append(f"{scenario.source}: {role} input {name!r} {what}")
    if problems:
        raise ScenarioError(problems)


def _check_foreign_parameters(resolved, instances):
    """A foreign FMU's parameters against its model description (registered models are resolved already)."""
    scenario, problems = resolved.scenario, []
    for role in ROLES:
        inst, component = instances[role], resolved.component(role)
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


def declared_set_point(controller):
    """q* = (q_ref1, q_ref2) from a controller FMU's start values, or None if it declares none.

    Parameters
    ----------
    controller : FmuInstance
        The controller instance, whose model description is read (no FMI call is made).

    Returns
    -------
    list of float or None
        ``[q_ref1, q_ref2]`` [rad], the start values of the controller's
        variables of these names; None if it lacks either of them.
    """
    names = ("q_ref1", "q_ref2")
    if not all(n in controller.variables for n in names):
        return None
    return [float(controller.variables[n].start) for n in names]


def open_system(resolved, fmu_dir="build/fmus"):
    """Instantiate, check, connect and initialise the scenario's FMUs.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved (:func:`orchestrator.cosim.resolve.resolve`).
    fmu_dir : path-like
        Where flexcosim's own models are (built there if missing or stale).

    Returns
    -------
    System
        Initialised instances; use it as a context manager to free them.

    Raises
    ------
    ScenarioError
        An unknown model, a missing FMU file, a foreign FMU's parameter that
        it does not declare, or a connection that does not fit.
    FmuError
        An FMU that cannot be loaded or initialised.

    Notes
    -----
    Connections default to outputs-to-inputs by name; every input must be fed exactly once.
    """
    scenario = resolved.scenario
    remove_dead_unpacked()  # what killed runs could not clean up
    paths = fmu_files(scenario, fmu_dir)
    instances = {}
    try:
        for role in ROLES:
            instances[role] = FmuInstance(paths[role], role)
        links = list(scenario.connections) and [(*a.split(".", 1), *b.split(".", 1)) for a, b in scenario.connections]
        links = links or _by_name(instances["plant"], instances["controller"])
        _check_foreign_parameters(resolved, instances)
        _check_links(scenario, instances, links)
        for role in ROLES:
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
        _close(instances.values())
        raise
    return System(instances["plant"], instances["controller"], links)
