"""From a validated scenario to connected FMU instances: the plant and one controller."""
import dataclasses

from ..fmu.build import MODELS, build_all
from .instance import FmuError, FmuInstance
from .scenario import ScenarioError

ROLES = ("plant", "controller")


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
        for role in ROLES:
            self.instance(role).close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def fmu_files(scenario, fmu_dir):
    """The .fmu of each role, building flexcosim's own models if they are missing or stale."""
    if any(not getattr(scenario, r).fmu.endswith(".fmu") for r in ROLES):
        build_all(scenario.model_dir(fmu_dir), fmi=scenario.fmi_version)
    paths = {}
    for role in ROLES:
        value = getattr(scenario, role).fmu
        if not value.endswith(".fmu") and value not in MODELS:
            raise ScenarioError([f"{scenario.source}: {role}.fmu: unknown model {value!r}; use one of "
                                 f"{', '.join(MODELS)} or a path to a .fmu file"])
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


def _check_parameters(scenario, instances):
    problems = []
    for role in ROLES:
        inst = instances[role]
        for name, value in getattr(scenario, role).parameters.items():
            try:
                inst.check_value(name, value)
                if inst.variables[name].causality != "parameter":
                    problems.append(f"{scenario.source}: {role}.parameters.{name}: is an "
                                    f"{inst.variables[name].causality}, not a parameter")
            except FmuError as error:
                problems.append(f"{scenario.source}: {role}.parameters.{name}: {error}")
    if problems:
        raise ScenarioError(problems)


def open_system(scenario, fmu_dir="build/fmus"):
    """Instantiate, check, connect and initialise the scenario's FMUs.

    Parameters are checked by name and type against each model description
    (an unknown name lists the close matches). Connections default to
    outputs-to-inputs by name; every input must be fed exactly once.
    """
    paths = fmu_files(scenario, fmu_dir)
    instances = {}
    try:
        for role in ROLES:
            instances[role] = FmuInstance(paths[role], role)
        links = list(scenario.connections) and [(*a.split(".", 1), *b.split(".", 1)) for a, b in scenario.connections]
        links = links or _by_name(instances["plant"], instances["controller"])
        _check_parameters(scenario, instances)
        _check_links(scenario, instances, links)
        for role in ROLES:
            instances[role].initialize(getattr(scenario, role).parameters, scenario.start_time)
    except BaseException:
        for inst in instances.values():
            inst.close()
        raise
    return System(instances["plant"], instances["controller"], links)
