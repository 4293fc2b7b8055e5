"""Export a scenario's system for other FMI tools: an OSP folder (libcosim) or an SSP 1.0 archive.

Both carry every component (its FMU, parameter values and communication
step) and every connection, whole-component connections expanded as
flexcosim runs them (:func:`orchestrator.cosim.system.links`). The base step
is the smallest step; a component's own step is OSP's ``stepSize`` where it
differs from it. SSP 1.0 has no step sizes (``DefaultExperiment`` has only
start and stop times), so the SSD gives them as OSP's annotations, which
libcosim's SSP reader takes and other tools may ignore: ``osp:StepSizeHint``
on every component and ``osp:FixedStepAlgorithm baseStepSize`` on the
default experiment.

Neither format can express the master's ``gauss-seidel`` ordering, a
connection's ``delay_steps`` or a component's sampler ``timing``:
libcosim's fixed-step algorithm (and fmpy's SSP simulator) is Jacobi.
Exporting a gauss-seidel scenario therefore says that the exported system
runs as ``master.algorithm = "jacobi"``; a delay or a timing is an error, and
so is a connection of variables of another type than Real (this export writes
Real connectors only).
"""
import dataclasses
import math
import shutil
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, register_namespace, tostring

from ..cosim.results import ensure_folder
from ..cosim.system import open_system
from ..errors import FlexcosimError
from ..storage import atomic_write

OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_SSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"  # the osp: annotations of an SSD
OSP_ANNOTATION = "com.opensimulationplatform"
# flexcosim's own annotation of the default experiment: what a run records (output_interval, record)
FLEXCOSIM_NS = "https://github.com/flexcosim/SSP/Annotations"
FLEXCOSIM_ANNOTATION = "org.flexcosim"


@dataclasses.dataclass(frozen=True)
class Part:
    """What an export writes of one component.

    Attributes
    ----------
    path : pathlib.Path
        Its FMU file.
    step : float
        Its communication step [s].
    parameters : list
        ``(name, type, value)`` of each parameter value the scenario sets.
    connectors : list
        ``(name, causality, unit)`` of each of its Real inputs and outputs.
    """

    path: Path
    step: float
    parameters: list
    connectors: list


def _refusals(scenario, links, instances):
    """What OSP and SSP cannot express: each non-ideal sampler timing, each delayed connection, and (as
    exported here, of Real connectors only) each connection of another type."""
    problems = []
    for name in scenario.names:
        timing = scenario.component(name).timing
        if not timing.ideal:
            given = ", ".join(f"{key} = {getattr(timing, key)!r}"
                              for key in ("computation_delay", "jitter", "drop_probability") if getattr(timing, key))
            problems.append(f"{scenario.source}: {name}.timing: {given}: OSP and SSP systems cannot express a "
                            f"sampler's computation delay, jitter or drops")
    for link in links:
        if link.delay:
            master = (f" (master.delay_steps = {scenario.delay_steps} delays the connections from controller "
                      f"that give no delay_steps)" if scenario.delay_steps and link.source == "controller" else "")
            problems.append(f"{scenario.source}: {link.origin or 'connections (by name)'}: {link}: OSP and SSP "
                            f"systems cannot express a delay{master}")
        kinds = {instances[n].variables[v].type for n, v in ((link.source, link.output), (link.target, link.input))}
        if kinds - {"Real", "Float64"}:
            problems.append(f"{scenario.source}: {link.origin or 'connections (by name)'}: {link}: joins "
                            f"{' and '.join(sorted(kinds))} variables; flexcosim exports Real connections only")
    return problems


def _part(instance, resolved_component, step):
    """The :class:`Part` of one opened component."""
    parameters = [(name, instance.variables[name].type, value) for name, value in resolved_component.values.items()]
    connectors = [(v.name, v.causality, v.unit) for v in instance.variables.values()
                  if v.causality in ("input", "output") and v.type == "Real"]
    return Part(instance.path, step, parameters, connectors)


def system_facts(resolved, fmu_dir):
    """The links and components of a scenario's system, checked by opening it once.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.

    Returns
    -------
    links : list of Link
        Every connection, whole components expanded (:attr:`orchestrator.cosim.system.System.links`).
    parts : dict
        Component name -> :class:`Part`, in the order of the scenario.

    Raises
    ------
    FlexcosimError
        A component's sampler timing or a connection's delay (listing each), or a scenario or FMU problem.
    """
    scenario = resolved.scenario
    with open_system(resolved, fmu_dir) as system:
        problems = _refusals(scenario, system.links, system.instances)
        if problems:
            raise FlexcosimError("\n  ".join(["the system cannot be exported:"] + problems))
        parts = {name: _part(inst, resolved.component(name), scenario.component(name).step)
                 for name, inst in system.instances.items()}
        return list(system.links), parts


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
        The XML file: ``BaseStepSize`` the smallest step, one ``Simulator`` per
        component (with ``stepSize`` where its step differs) and one
        ``VariableConnection`` per connected variable.

    Raises
    ------
    FlexcosimError
        A delay or a sampler timing (no OSP equivalent), or a scenario or FMU problem.
    """
    scenario = resolved.scenario
    links, parts = system_facts(resolved, fmu_dir)
    out = ensure_folder(out)
    root = Element("OspSystemStructure", {"xmlns": OSP_NS, "version": "0.1"})
    SubElement(root, "StartTime").text = repr(scenario.start_time)
    SubElement(root, "BaseStepSize").text = repr(scenario.base_step)
    SubElement(root, "Algorithm").text = "fixedStep"
    simulators = SubElement(root, "Simulators")
    for name, part in parts.items():
        shutil.copy2(part.path, out / part.path.name)
        own = {"stepSize": repr(part.step)} if part.step != scenario.base_step else {}
        sim = SubElement(simulators, "Simulator", {"name": name, "source": part.path.name, **own})
        values = SubElement(sim, "InitialValues")
        for variable, kind, value in part.parameters:
            SubElement(SubElement(values, "InitialValue", {"variable": variable}), kind,
                       {"value": _text(value, kind)})
    connections = SubElement(root, "Connections")
    for link in links:
        c = SubElement(connections, "VariableConnection")
        SubElement(c, "Variable", {"simulator": link.source, "name": link.output})
        SubElement(c, "Variable", {"simulator": link.target, "name": link.input})
    target = out / "OspSystemStructure.xml"
    target.write_bytes(_xml(root))
    return target


def _q(ns, tag):
    return f"{{{ns}}}{tag}"


def _annotation(parent, kind, ns, tag, attributes):
    """``<ssc:Annotation type=kind>`` holding ``<tag .../>`` of ``ns``, in the element's one ``<ssd:Annotations>``."""
    annotations = parent.find(_q(SSD_NS, "Annotations"))
    if annotations is None:
        annotations = SubElement(parent, _q(SSD_NS, "Annotations"))
    return SubElement(SubElement(annotations, _q(SSC_NS, "Annotation"), {"type": kind}), _q(ns, tag), attributes)


def _osp_annotation(parent, tag, attributes):
    """OSP's annotation ``<osp:tag .../>``, for libcosim's SSP reader; returns it."""
    return _annotation(parent, OSP_ANNOTATION, OSP_SSP_NS, tag, attributes)


def _recording(experiment, scenario):
    """flexcosim's ``<fc:Recording>``: the scenario's ``output_interval`` and ``record``, where it sets them."""
    if scenario.output_interval is None and scenario.record is None:
        return
    attributes = {} if scenario.output_interval is None else {"outputInterval": repr(scenario.output_interval)}
    recording = _annotation(experiment, FLEXCOSIM_ANNOTATION, FLEXCOSIM_NS, "Recording", attributes)
    for component, variable in scenario.record or ():
        SubElement(recording, _q(FLEXCOSIM_NS, "Record"), {"column": component + (f".{variable}" if variable else "")})


def _ssd_component(elements, scenario, name, part):
    """One ``ssd:Component``: its connectors, parameter values and step (``osp:StepSizeHint``)."""
    comp = SubElement(elements, _q(SSD_NS, "Component"), {
        "name": name, "type": "application/x-fmu-sharedlibrary", "source": f"resources/{part.path.name}"})
    connectors = SubElement(comp, _q(SSD_NS, "Connectors"))
    for variable, causality, unit in part.connectors:
        c = SubElement(connectors, _q(SSD_NS, "Connector"), {"name": variable, "kind": causality})
        SubElement(c, _q(SSC_NS, "Real"), {"unit": unit} if unit else {})
    if part.parameters:
        binding = SubElement(SubElement(comp, _q(SSD_NS, "ParameterBindings")), _q(SSD_NS, "ParameterBinding"))
        pset = SubElement(SubElement(binding, _q(SSD_NS, "ParameterValues")), _q(SSV_NS, "ParameterSet"),
                          {"version": "1.0", "name": f"{scenario.name}_{name}"})
        params = SubElement(pset, _q(SSV_NS, "Parameters"))
        for variable, kind, value in part.parameters:
            SubElement(SubElement(params, _q(SSV_NS, "Parameter"), {"name": variable}), _q(SSV_NS, kind),
                       {"value": _text(value, kind)})
    _osp_annotation(comp, "StepSizeHint", {"value": repr(part.step)})


def ssd_tree(scenario, links, parts):
    """The SystemStructure.ssd element tree (SSP 1.0) of a scenario.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario: its name, start and stop time [s] and base step.
    links : list of Link
        The connections, as :func:`system_facts` gives them.
    parts : dict
        Component name -> :class:`Part`, as :func:`system_facts` gives them.

    Returns
    -------
    xml.etree.ElementTree.Element
        The ``SystemStructureDescription`` root: one component per
        component of the scenario with its connectors, parameter values and
        step, the connections, and the default experiment with the base step.
    """
    root = Element(_q(SSD_NS, "SystemStructureDescription"), {"version": "1.0", "name": scenario.name})
    system = SubElement(root, _q(SSD_NS, "System"), {"name": scenario.name})
    elements = SubElement(system, _q(SSD_NS, "Elements"))
    for name, part in parts.items():
        _ssd_component(elements, scenario, name, part)
    connections = SubElement(system, _q(SSD_NS, "Connections"))
    for link in links:
        SubElement(connections, _q(SSD_NS, "Connection"), {"startElement": link.source, "startConnector": link.output,
                                                           "endElement": link.target, "endConnector": link.input})
    experiment = SubElement(root, _q(SSD_NS, "DefaultExperiment"), {"startTime": repr(scenario.start_time),
                                                                    "stopTime": repr(scenario.stop_time)})
    algorithm = _osp_annotation(experiment, "Algorithm", {})
    SubElement(algorithm, _q(OSP_SSP_NS, "FixedStepAlgorithm"), {"baseStepSize": repr(scenario.base_step)})
    _recording(experiment, scenario)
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
        A delay or a sampler timing (no SSP equivalent), ``out`` an existing folder, or a scenario, FMU or
        file problem.
    """
    scenario = resolved.scenario
    out = Path(out)
    if out.is_dir():
        raise FlexcosimError(f"{out} is a folder; an SSP export is one archive file, e.g. {out / scenario.name}.ssp")
    links, parts = system_facts(resolved, fmu_dir)
    for prefix, ns in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("osp", OSP_SSP_NS), ("fc", FLEXCOSIM_NS)):
        register_namespace(prefix, ns)
    ensure_folder(out.parent)

    def write(handle):
        with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", _xml(ssd_tree(scenario, links, parts)))
            for path in sorted({part.path for part in parts.values()}):
                z.write(path, f"resources/{path.name}")

    try:
        atomic_write(out, write, mode="wb")
    except OSError as error:
        raise FlexcosimError(f"cannot write {out}: {error.strerror or error}") from None
    return out


#: The tools an export can be meant for, and the formats each runs as the scenario.
CONSUMERS = {"flexcosim": ("ssp",), "libcosim": ("osp", "ssp"), "fmpy": ()}
_FMPY_SSP = ("fmpy's simulate_ssp applies none of an SSD's parameter bindings, nor its stop time or steps "
             "(it sets only its parameter_set argument, Real, Integer and Boolean values named "
             "<component>.<variable>, and its own stop_time and step_size)")


def check_consumer(fmt, consumer):
    """Refuse an export for a tool that would not run it as the scenario, before anything is written.

    Parameters
    ----------
    fmt : {"osp", "ssp"}
        The format asked for.
    consumer : str or None
        A key of :data:`CONSUMERS`, or None for no particular tool (:func:`note` then warns).

    Raises
    ------
    FlexcosimError
        An unknown consumer, or one that cannot run ``fmt`` as the scenario: fmpy reads no SSD
        parameters (:data:`_FMPY_SSP`) and no OSP system; flexcosim reads no OSP folder.
    """
    if consumer is None:
        return
    if consumer not in CONSUMERS:
        raise FlexcosimError(f"--for {consumer!r}: unknown; expected one of {', '.join(CONSUMERS)}")
    if fmt not in CONSUMERS[consumer]:
        why = _FMPY_SSP if consumer == "fmpy" and fmt == "ssp" else f"{consumer} does not read an {fmt.upper()} system"
        what = ("export --format ssp without --for, and pass its values as simulate_ssp's parameter_set (the "
                "README shows how)" if consumer == "fmpy" else f"export --format {CONSUMERS[consumer][0]}")
        raise FlexcosimError(f"--format {fmt} --for {consumer}: refused, as {why}; {what}")


def note(scenario, fmt="osp", consumer=None):
    """What the exported system's semantics are, for the user.

    Parameters
    ----------
    scenario : Scenario
        The exported scenario; only its ``algorithm`` matters.
    fmt : {"osp", "ssp"}
        The format written.
    consumer : str, optional
        The tool it is for (:func:`check_consumer` has passed it); the fmpy warning is for none in particular.

    Returns
    -------
    str
        A message: a jacobi scenario is exported as it runs; a gauss-seidel one
        runs as ``master.algorithm = 'jacobi'`` once exported. For SSP meant
        for no tool in particular, a second line warns that fmpy's
        ``simulate_ssp`` applies none of the SSD's parameter bindings, times or
        steps (it reads them only from its arguments), so the archive does not
        run as the scenario there.
    """
    if scenario.algorithm == "jacobi":
        text = "the exported system runs as the scenario's jacobi master"
    else:
        text = ("note: OSP and SSP masters are Jacobi-style; this gauss-seidel scenario's exported system runs as "
                "master.algorithm = 'jacobi' (compare with flexcosim run --set master.algorithm=jacobi)")
    if fmt == "ssp" and consumer is None:
        text += (f"\nwarning: {_FMPY_SSP}, so it runs every FMU with its defaults there; flexcosim run and "
                 f"libcosim's from_ssp_file apply them (--for fmpy refuses this export)")
    return text
