"""Read an SSP 1.0 archive as a scenario: its FMUs, parameter bindings, connections, times and steps.

:func:`raw_scenario` turns ``SystemStructure.ssd`` into the raw dict that a
scenario TOML file parses to, so the same validation, resolution and master
take it (``flexcosim run system.ssp``, ``--set`` included). What it reads:

- each ``ssd:Component`` (an FMU under the archive's ``resources/``) becomes a
  component of that name whose ``fmu`` is the FMU extracted into the cache
  folder under its SHA-256: flexcosim runs it as a foreign FMU;
- its step is OSP's ``osp:StepSizeHint``, else the default experiment's
  ``osp:FixedStepAlgorithm baseStepSize`` (the annotations that
  :mod:`orchestrator.interop.export` writes and libcosim reads), else none:
  the scenario then asks for ``<component>.step``;
- its parameters are the ``ssd:ParameterBindings`` of type
  ``application/x-ssp-parameter-set``, inline or in an ``.ssv`` of the
  archive; those of the system name ``<component>.<variable>`` and take
  precedence, and a later binding takes precedence over an earlier one (SSP 1.0);
- each ``ssd:Connection`` between two components becomes one connection;
- ``DefaultExperiment`` gives ``start_time`` and ``stop_time``, and
  flexcosim's own annotation ``fc:Recording`` there (written by the export)
  ``output_interval`` and ``record``; the master is ``jacobi``, the
  fixed-step master of SSP tools and of the export.

Anything that would change what runs and that flexcosim cannot express is
refused, naming the archive and the element: nested systems, system
connectors, signal dictionaries, parameter mappings, connection
transformations, another component type. Geometry, graphics, units and
annotations are left out: they do not change the run.
"""
import hashlib
import posixpath
import zipfile
import zlib
from urllib.parse import unquote, urlsplit
from xml.etree import ElementTree

from ..cosim.scenario import TOP_KEYS
from ..errors import ScenarioError
from ..storage import cache_dir, store_once
from .export import FLEXCOSIM_NS, OSP_SSP_NS, SSC_NS, SSD_NS, SSV_NS

SSD = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET = "application/x-ssp-parameter-set"
_IGNORED = {"Annotations", "ElementGeometry", "ConnectorGeometry", "ConnectionGeometry", "SystemGeometry",
            "GraphicalElements", "Units", "Enumerations"}  # no effect on the run
# what reading a damaged member raises: a bad header or CRC, cut-short or corrupt deflate data
_DAMAGED = (zipfile.BadZipFile, OSError, EOFError, zlib.error)
_VALUE = {"Real": float, "Integer": int, "String": str,
          "Boolean": lambda text: {"true": True, "1": True, "false": False, "0": False}[text.strip()]}


class _Reader:
    """One archive being read: its zip, its name for messages, the problems found."""

    def __init__(self, path, archive):
        self.path, self.zip, self.problems = path, archive, []

    def problem(self, where, message):
        self.problems.append(f"{self.path}: {where}: {message}")

    def member(self, uri, where):
        """The archive member that a relative URI of the SSD names, or None (a problem recorded)."""
        parts = urlsplit(uri)
        name = posixpath.normpath(unquote(parts.path)) if parts.path else ""
        if parts.scheme or parts.netloc or name.startswith(("/", "..")) or not name or name == ".":
            self.problem(where, f"source {uri!r} must be a path inside the archive, e.g. resources/X.fmu")
            return None
        if name not in self.zip.namelist():
            self.problem(where, f"source {uri!r}: the archive has no {name}")
            return None
        return name

    def xml(self, name, where):
        """The root element of an XML member, or None (a problem recorded)."""
        try:
            return ElementTree.fromstring(self.zip.read(name))
        except ElementTree.ParseError as error:
            self.problem(where, f"{name} is not well-formed XML: {error}")
        except (*_DAMAGED, ValueError) as error:
            self.problem(where, f"cannot read {name}: {error}")
        return None


def _local(element):
    """``(namespace, local name)`` of an element's tag."""
    namespace, _, local = element.tag[1:].partition("}") if element.tag.startswith("{") else ("", "", element.tag)
    return namespace, local


def _children(reader, element, where, known):
    """The children of ``element`` by local name, each known one in the SSD namespace; others are problems."""
    out = {}
    for child in element:
        namespace, local = _local(child)
        if local in _IGNORED and namespace == SSD_NS:
            continue
        if namespace != SSD_NS or local not in known:
            reader.problem(f"{where}/{local}", f"flexcosim cannot run this element ({child.tag}); it reads "
                                               f"{', '.join(sorted(known)) or 'no element'} here")
            continue
        out.setdefault(local, []).append(child)
    return out


def _annotated(element, ns, tag):
    """The annotation element ``tag`` of namespace ``ns`` under an element's ``ssd:Annotations``, or None."""
    for annotation in element.findall(f"{{{SSD_NS}}}Annotations/{{{SSC_NS}}}Annotation"):
        found = annotation.find(f"{{{ns}}}{tag}")
        if found is not None:
            return found
    return None


def _osp(element, tag):
    """The attributes of the OSP annotation ``osp:tag`` under an element's ``ssd:Annotations``, or {}."""
    found = _annotated(element, OSP_SSP_NS, tag)
    return {} if found is None else found.attrib


def _recording(reader, experiment, raw, where):
    """flexcosim's ``fc:Recording`` of an exported scenario: its ``output_interval`` and ``record``, into ``raw``."""
    recording = _annotated(experiment, FLEXCOSIM_NS, "Recording")
    if recording is None:
        return
    interval = _number(reader, recording.attrib, "outputInterval", f"{where}: fc:Recording")
    if interval is not None:
        raw["output_interval"] = interval
    columns = [r.get("column", "") for r in recording.findall(f"{{{FLEXCOSIM_NS}}}Record")]
    if columns:
        raw["record"] = columns


def _number(reader, attributes, key, where):
    """A float attribute, or None if absent (a problem recorded if it is not a number)."""
    if key not in attributes:
        return None
    try:
        return float(attributes[key])
    except ValueError:
        reader.problem(where, f"{key} = {attributes[key]!r} is not a number")
        return None


def _parameter_set(reader, element, where):
    """Name -> value of an ``ssv:ParameterSet``."""
    values = {}
    for parameter in element.findall(f"{{{SSV_NS}}}Parameters/{{{SSV_NS}}}Parameter"):
        name, here = parameter.get("name", ""), f"{where}/Parameter[@name={parameter.get('name')!r}]"
        typed = [child for child in parameter if _local(child)[0] == SSV_NS and _local(child)[1] != "Annotations"]
        kind = _local(typed[0])[1] if len(typed) == 1 else None
        if kind not in _VALUE:
            reader.problem(here, f"must hold one value of {', '.join(_VALUE)}, got "
                                 f"{', '.join(_local(c)[1] for c in typed) or 'none'}")
            continue
        text = typed[0].get("value")
        if text is None:
            reader.problem(here, f"ssv:{kind} has no value")
            continue
        try:
            values[name] = _VALUE[kind](text)
        except (ValueError, KeyError):
            reader.problem(here, f"value {text!r} is not an ssv:{kind}")
    return values


def _bindings(reader, element, where):
    """Name -> value of every parameter binding of a component or system, later ones taking precedence."""
    values = {}
    for block in element.findall(f"{{{SSD_NS}}}ParameterBindings"):
        for i, binding in enumerate(block, 1):
            here = f"{where}/ParameterBinding[{i}]"
            if _local(binding) != (SSD_NS, "ParameterBinding"):
                reader.problem(here, f"unknown element {binding.tag} in ssd:ParameterBindings")
                continue
            if binding.get("type", PARAMETER_SET) != PARAMETER_SET or binding.get("sourceBase", "SSD") != "SSD":
                reader.problem(here, f"flexcosim reads parameter sets ({PARAMETER_SET}) resolved against the SSD, "
                                     f"got type {binding.get('type')!r}, sourceBase {binding.get('sourceBase')!r}")
                continue
            parts = _children(reader, binding, here, {"ParameterValues"})  # a ParameterMapping is refused
            if binding.get("source"):
                name = reader.member(binding.get("source"), here)
                root = reader.xml(name, here) if name else None
                sets = [root] if root is not None else []
            else:
                sets = [s for v in parts.get("ParameterValues", []) for s in v]
            prefix = binding.get("prefix", "")
            for pset in sets:
                if _local(pset) != (SSV_NS, "ParameterSet"):
                    reader.problem(here, f"holds {pset.tag}, not an ssv:ParameterSet")
                    continue
                for name, value in _parameter_set(reader, pset, here).items():
                    if not name.startswith(prefix):
                        reader.problem(here, f"parameter {name!r} does not start with the prefix {prefix!r}")
                        continue
                    values[name[len(prefix):]] = value
    return values


def _component(reader, element, base_step):
    """``(name, raw component table, connector names, FMU member)`` of one ``ssd:Component``."""
    name = element.get("name", "")
    where = f"{SSD}: Component {name!r}"
    _children(reader, element, where, {"Connectors", "ParameterBindings"})
    kind, implementation = element.get("type", FMU_TYPE), element.get("implementation", "any")
    if kind != FMU_TYPE or implementation not in ("any", "CoSimulation"):
        reader.problem(where, f"flexcosim runs FMUs for co-simulation ({FMU_TYPE}), got type {kind!r}, "
                              f"implementation {implementation!r}")
    if name in TOP_KEYS:  # a scenario key: the component's table would replace its value
        reader.problem(where, f"{name!r} is a key of a scenario, so flexcosim cannot name a component so")
    member = reader.member(element.get("source", ""), where)
    step = _number(reader, _osp(element, "StepSizeHint"), "value", f"{where}: osp:StepSizeHint")
    table = {"fmu": member, "parameters": _bindings(reader, element, where)}
    step = base_step if step is None else step
    if step is not None:  # else the scenario asks for <name>.step
        table["step"] = step
    connectors = {c.get("name") for c in element.findall(f"{{{SSD_NS}}}Connectors/{{{SSD_NS}}}Connector")}
    return name, table, connectors, member


def _connections(reader, system, connectors):
    """The ``ssd:Connection`` s as scenario connections, each end a declared connector of a component."""
    out = []
    for i, connection in enumerate(system.findall(f"{{{SSD_NS}}}Connections/{{{SSD_NS}}}Connection"), 1):
        ends = [(connection.get(f"{side}Element"), connection.get(f"{side}Connector")) for side in ("start", "end")]
        where = f"{SSD}: Connection[{i}] " + " -> ".join(f"{e or '(system)'}.{c}" for e, c in ends)
        _children(reader, connection, where, set())  # a transformation is refused
        for element, connector in ends:
            if element is None:
                reader.problem(where, "connects a connector of the system; flexcosim connects components only")
            elif element not in connectors:
                reader.problem(where, f"no component {element!r} in the system")
            elif connector not in connectors[element]:
                reader.problem(where, f"component {element!r} declares no connector {connector!r}")
        out.append({"from": ".".join(ends[0]), "to": ".".join(ends[1])} if all(e for e, _ in ends) else None)
    return [c for c in out if c]


def _extract(reader, member):
    """The path of an FMU of the archive, stored once in the cache folder under its SHA-256 and its name."""
    try:
        data = reader.zip.read(member)
        path = store_once(cache_dir() / "ssp" / hashlib.sha256(data).hexdigest() / posixpath.basename(member), data)
    except _DAMAGED as error:
        reader.problem(member, f"cannot extract it: {getattr(error, 'strerror', None) or error}")
        return None
    return str(path)


def _read(reader):
    """The raw scenario of the open archive (problems collected in ``reader``)."""
    if SSD not in reader.zip.namelist():
        reader.problem(SSD, "is missing: an SSP archive holds its system there")
        return None
    root = reader.xml(SSD, SSD)
    if root is None:
        return None
    if _local(root) != (SSD_NS, "SystemStructureDescription"):
        reader.problem(SSD, f"the root element is {root.tag}, not an SSP 1.0 ssd:SystemStructureDescription")
        return None
    parts = _children(reader, root, SSD, {"System", "DefaultExperiment"})
    system = (parts.get("System") or [None])[0]
    if system is None:
        reader.problem(SSD, "has no ssd:System")
        return None
    where = f"{SSD}: System {system.get('name')!r}"
    inner = _children(reader, system, where, {"Elements", "Connections", "Connectors", "ParameterBindings"})
    if system.findall(f"{{{SSD_NS}}}Connectors/{{{SSD_NS}}}Connector"):
        reader.problem(f"{where}/Connectors", "the system's own inputs and outputs have no flexcosim equivalent")
    for elements in inner.get("Elements", []):
        _children(reader, elements, f"{where}/Elements", {"Component"})  # nested systems, signal dictionaries
    raw = {"name": root.get("name", ""), "master": {"algorithm": "jacobi"}}
    if root.get("description"):
        raw["description"] = root.get("description")
    experiment = (parts.get("DefaultExperiment") or [None])[0]
    base_step = None
    if experiment is not None:
        here = f"{SSD}: DefaultExperiment"
        for key, attribute in (("start_time", "startTime"), ("stop_time", "stopTime")):
            value = _number(reader, experiment.attrib, attribute, here)
            if value is not None:
                raw[key] = value
        base_step = _number(reader, _osp(experiment, "FixedStepAlgorithm"), "baseStepSize",
                            f"{here}: osp:FixedStepAlgorithm")
        _recording(reader, experiment, raw, here)
    connectors, members = {}, {}
    for element in system.findall(f"{{{SSD_NS}}}Elements/{{{SSD_NS}}}Component"):
        name, table, declared, member = _component(reader, element, base_step)
        if name in connectors:
            reader.problem(f"{SSD}: Component {name!r}", "a second component of this name")
        raw[name], connectors[name], members[name] = table, declared, member
    for name, value in _bindings(reader, system, where).items():  # the system's bindings take precedence
        component, dot, variable = name.partition(".")
        if not dot or component not in connectors:
            reader.problem(f"{where}/ParameterBindings", f"parameter {name!r} names no component "
                                                         f"('<component>.<variable>')")
        else:
            raw[component]["parameters"][variable] = value
    raw["connections"] = _connections(reader, system, connectors)
    if reader.problems:
        return None
    for name, member in members.items():
        raw[name]["fmu"] = _extract(reader, member)
    return raw


def raw_scenario(path):
    """The raw scenario dict of an SSP 1.0 archive, as a scenario TOML file would parse to.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` archive.

    Returns
    -------
    dict
        ``name``, ``start_time`` and ``stop_time`` (where the default experiment
        gives them), ``master.algorithm = "jacobi"``, one table per component
        (its extracted FMU, its step where the SSD gives one, its parameters)
        and the connections; :func:`orchestrator.cosim.scenario.validate` checks it.

    Raises
    ------
    ScenarioError
        The file is not a readable zip archive, has no SystemStructure.ssd, or
        holds what flexcosim cannot run; each problem names the archive and the element.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            reader = _Reader(path, archive)
            raw = _read(reader)
    except FileNotFoundError:
        raise ScenarioError([f"{path}: no such SSP archive"]) from None
    except _DAMAGED as error:
        raise ScenarioError([f"{path}: not a readable SSP archive (a zip file): {error}"]) from None
    if reader.problems:
        raise ScenarioError(reader.problems)
    return raw
