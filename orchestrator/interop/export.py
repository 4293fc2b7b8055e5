"""Export a scenario's system for other FMI tools: an OSP folder (libcosim) or an SSP 1.0 archive.

Both carry the FMUs, every connection and the scenario's parameter values.
Neither format can express the master's ``gauss-seidel`` ordering or a
``delay_steps``: libcosim's fixed-step algorithm (and fmpy's SSP simulator) is
Jacobi. Exporting a gauss-seidel scenario therefore says that the exported
system runs as ``master.algorithm = "jacobi"``, and a delay is an error.
"""
import math
import shutil
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from ..errors import FlexcosimError
from ..cosim.resolve import ROLES
from ..cosim.results import _atomic_write, ensure_folder
from ..cosim.system import open_system

OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def _system_facts(resolved, fmu_dir):
    """Links, FMU paths and typed parameters, checked by opening the system once."""
    scenario = resolved.scenario
    if scenario.delay_steps:
        raise FlexcosimError(f"{scenario.source}: master.delay_steps = {scenario.delay_steps}: OSP and SSP "
                             f"systems cannot express a delay")
    with open_system(resolved, fmu_dir) as system:
        facts = dict(links=list(system.links), paths={}, parameters={}, connectors={})
        for role in ROLES:
            inst = system.instance(role)
            facts["paths"][role] = inst.path
            facts["parameters"][role] = [(name, inst.variables[name].type, value)
                                         for name, value in resolved.component(role).values.items()]
            facts["connectors"][role] = [(v.name, v.causality, v.unit) for v in inst.variables.values()
                                         if v.causality in ("input", "output") and v.type == "Real"]
    return facts


def _text(value, kind):
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Real" and not math.isfinite(value):  # xs:double spells them INF, -INF, NaN
        return {math.inf: "INF", -math.inf: "-INF"}.get(value, "NaN")
    return repr(float(value)) if kind == "Real" else str(value)


def _xml(root):
    indent(root)
    return b'<?xml version="1.0" encoding="utf-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def osp(resolved, out, fmu_dir="build/fmus"):
    """Write an OSP system structure for libcosim: ``out/OspSystemStructure.xml`` and the FMUs.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved.
    out : path-like
        The folder to write (created if missing).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.

    Returns
    -------
    pathlib.Path
        The XML file.

    Raises
    ------
    FlexcosimError
        A delay (no OSP equivalent), or a scenario or FMU problem.
    """
    scenario = resolved.scenario
    facts = _system_facts(resolved, fmu_dir)
    out = ensure_folder(out)
    root = Element("OspSystemStructure", {"xmlns": OSP_NS, "version": "0.1"})
    SubElement(root, "StartTime").text = repr(scenario.start_time)
    SubElement(root, "BaseStepSize").text = repr(scenario.plant.step)
    SubElement(root, "Algorithm").text = "fixedStep"
    simulators = SubElement(root, "Simulators")
    for role in ROLES:
        path = facts["paths"][role]
        shutil.copy2(path, out / path.name)
        sim = SubElement(simulators, "Simulator", {"name": role, "source": path.name,
                                                   "stepSize": repr(getattr(scenario, role).step)})
        values = SubElement(sim, "InitialValues")
        for name, kind, value in facts["parameters"][role]:
            SubElement(SubElement(values, "InitialValue", {"variable": name}), kind,
                       {"value": _text(value, kind)})
    connections = SubElement(root, "Connections")
    for src_role, src, dst_role, dst in facts["links"]:
        c = SubElement(connections, "VariableConnection")
        SubElement(c, "Variable", {"simulator": src_role, "name": src})
        SubElement(c, "Variable", {"simulator": dst_role, "name": dst})
    target = out / "OspSystemStructure.xml"
    target.write_bytes(_xml(root))
    return target


def ssd_tree(scenario, facts):
    """The SystemStructure.ssd element tree (SSP 1.0) of a scenario.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario: its name, start and stop time [s].
    facts : dict
        What :func:`_system_facts` found by opening the system: ``links``
        (``(from_role, from_name, to_role, to_name)`` tuples), ``paths``
        (role -> FMU file), ``parameters`` (role -> ``(name, type, value)``)
        and ``connectors`` (role -> ``(name, causality, unit)`` of its Real
        inputs and outputs).

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``SystemStructureDescription`` root: one component per role with
        its connectors and parameter values, the connections, and the default
        experiment.
    """
    q = lambda ns, tag: f"{{{ns}}}{tag}"  # noqa: E731
    root = Element(q(SSD_NS, "SystemStructureDescription"), {"version": "1.0", "name": scenario.name})
    system = SubElement(root, q(SSD_NS, "System"), {"name": scenario.name})
    elements = SubElement(system, q(SSD_NS, "Elements"))
    for role in ROLES:
        path = facts["paths"][role]
        comp = SubElement(elements, q(SSD_NS, "Component"), {
            "name": role, "type": "application/x-fmu-sharedlibrary", "source": f"resources/{path.name}"})
        connectors = SubElement(comp, q(SSD_NS, "Connectors"))
        for name, causality, unit in facts["connectors"][role]:
            c = SubElement(connectors, q(SSD_NS, "Connector"), {"name": name, "kind": causality})
            SubElement(c, q(SSC_NS, "Real"), {"unit": unit} if unit else {})
        if facts["parameters"][role]:
            binding = SubElement(SubElement(comp, q(SSD_NS, "ParameterBindings")), q(SSD_NS, "ParameterBinding"))
            pset = SubElement(SubElement(binding, q(SSD_NS, "ParameterValues")), q(SSV_NS, "ParameterSet"),
                              {"version": "1.0", "name": f"{scenario.name}_{role}"})
            params = SubElement(pset, q(SSV_NS, "Parameters"))
            for name, kind, value in facts["parameters"][role]:
                SubElement(SubElement(params, q(SSV_NS, "Parameter"), {"name": name}), q(SSV_NS, kind),
                           {"value": _text(value, kind)})
    connections = SubElement(system, q(SSD_NS, "Connections"))
    for src_role, src, dst_role, dst in facts["links"]:
        SubElement(connections, q(SSD_NS, "Connection"), {"startElement": src_role, "startConnector": src,
                                                          "endElement": dst_role, "endConnector": dst})
    SubElement(root, q(SSD_NS, "DefaultExperiment"), {"startTime": repr(scenario.start_time),
                                                      "stopTime": repr(scenario.stop_time)})
    return root


def ssp(resolved, out, fmu_dir="build/fmus"):
    """Write an SSP 1.0 archive: SystemStructure.ssd and resources/*.fmu.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved.
    out : path-like
        The ``.ssp`` file to write.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.

    Returns
    -------
    pathlib.Path
        The archive.

    Raises
    ------
    FlexcosimError
        A delay (no SSP equivalent), ``out`` an existing folder, or a scenario, FMU or file problem.
    """
    from xml.etree.ElementTree import register_namespace

    scenario = resolved.scenario
    out = Path(out)
    if out.is_dir():
        raise FlexcosimError(f"{out} is a folder; an SSP export is one archive file, e.g. {out / scenario.name}.ssp")
    facts = _system_facts(resolved, fmu_dir)
    for prefix, ns in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS)):
        register_namespace(prefix, ns)
    ensure_folder(out.parent)

    def write(handle):
        with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", _xml(ssd_tree(scenario, facts)))
            for role in ROLES:
                z.write(facts["paths"][role], f"resources/{facts['paths'][role].name}")

    try:
        _atomic_write(out, write, mode="wb")
    except OSError as error:
        raise FlexcosimError(f"cannot write {out}: {error.strerror or error}") from None
    return out


def note(scenario):
    """What the exported system's semantics are, for the user.

    Parameters
    ----------
    scenario : Scenario
        The exported scenario; only its ``algorithm`` matters.

    Returns
    -------
    str
        A one-line message: a jacobi scenario is exported as it runs; a
        gauss-seidel one runs as ``master.algorithm = 'jacobi'`` once exported.
    """
    if scenario.algorithm == "jacobi":
        return "the exported system runs as the scenario's jacobi master"
    return ("note: OSP and SSP masters are Jacobi-style; this gauss-seidel scenario's exported system runs as "
            "master.algorithm = 'jacobi' (compare with flexcosim run --set master.algorithm=jacobi)")
