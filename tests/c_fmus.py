"""Small FMUs in C that flexcosim did not make, built for the tests with the system compiler.

Each model is a spec here (its variables, in the order of their value references) and a C file in
``c_sources/`` with its behaviour; the FMI API around it is ``c_sources/fmi2_base.h`` or
``fmi3_base.h``, which enforce FMI's state machine (a call out of sequence is logged and returns an
error). The spec gives the model description and the C header ``model.h`` (value references, types,
causalities, start values), so the two cannot disagree; a stub that logs and returns an error is
generated for every FMI function the base does not define, from the standard's own declarations
(which fmpy ships). With ``C_FMU_TRACE`` naming a file, every call is appended to it.

Models (what each must give is in its C file):

- ``Counter`` (FMI 2.0): Integer ``n`` counts by ``step_by`` while ``enable``; Boolean ``odd``, String ``label``.
- ``Feedthrough2`` (FMI 2.0): a Real, an Integer, a Boolean and a String output, each from its input.
- ``Faulty`` (FMI 2.0): ``y = u``; fails at initialisation, at a step or at terminate, as its parameters say.
- ``Feedthrough3`` (FMI 3.0): an input and an output of every FMI 3.0 type but Clock.
- ``Clocked3`` (FMI 3.0): ``Feedthrough3`` with a clock declared besides.
"""
import dataclasses
import json
import re
import shutil
import subprocess
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

SOURCES = Path(__file__).resolve().parent / "c_sources"
PLATFORMS = {2: "linux64", 3: "x86_64-linux"}
_CODES = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s", "Float64": "d", "Float32": "f", "Int8": "1",
          "UInt8": "2", "Int16": "3", "UInt16": "4", "Int32": "5", "UInt32": "6", "Int64": "7", "UInt64": "8",
          "Binary": "x"}
_FIELDS = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s", "Float64": "d", "Float32": "f", "Int8": "i8",
           "UInt8": "u8", "Int16": "i16", "UInt16": "u16", "Int32": "i32", "UInt32": "u32", "Int64": "i64",
           "UInt64": "u64"}


@dataclasses.dataclass(frozen=True)
class Var:
    name: str
    type: str
    causality: str  # parameter, input, output (a Clock: input)
    start: object = None  # parameters and inputs
    depends: tuple = ()  # an output's direct dependencies (input names)
    unit: str | None = None


@dataclasses.dataclass(frozen=True)
class Model:
    name: str
    fmi: int
    source: str  # the C file in c_sources/
    variables: tuple
    extra: tuple = ()  # variables declared in the description only (the binary knows nothing of them)

    @property
    def guid(self):
        return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"flexcosim-tests/{self.name}")) + "}"


def _pairs(fmi3):
    """Feedthrough inputs and outputs of every type, with starts that show their kind."""
    kinds = (["Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
              "Boolean", "String", "Binary"] if fmi3 else ["Real", "Integer", "Boolean", "String"])
    names = {"Float64": "f64", "Float32": "f32", "Int8": "i8", "UInt8": "u8", "Int16": "i16", "UInt16": "u16",
             "Int32": "i32", "UInt32": "u32", "Int64": "i64", "UInt64": "u64", "Boolean": "b", "String": "s",
             "Binary": "x", "Real": "r", "Integer": "i"}
    starts = {"Float64": 0.5, "Float32": 0.25, "Int8": -100, "UInt8": 200, "Int16": -30000, "UInt16": 60000,
              "Int32": -2_000_000_000, "UInt32": 4_000_000_000, "Int64": -(2 ** 62), "UInt64": 2 ** 63 + 5,
              "Boolean": False, "String": "a", "Binary": b"\x01\x02\xff", "Real": 0.5, "Integer": 7}
    out = []
    for kind in kinds:
        unit = "m" if kind in ("Float64", "Real") else None
        out += [Var(f"{names[kind]}_in", kind, "input", starts[kind], unit=unit),
                Var(f"{names[kind]}_out", kind, "output", depends=(f"{names[kind]}_in",), unit=unit)]
    return out


COUNTER = Model("Counter", 2, "counter.c", (
    Var("first", "Integer", "parameter", 0), Var("step_by", "Integer", "input", 1),
    Var("enable", "Boolean", "input", True), Var("n", "Integer", "output"), Var("odd", "Boolean", "output"),
    Var("label", "String", "output")))
FEEDTHROUGH2 = Model("Feedthrough2", 2, "feedthrough2.c", (Var("gain", "Real", "parameter", 2.0), *_pairs(False)))
FAULTY = Model("Faulty", 2, "faulty.c", (
    Var("fail_init", "Boolean", "parameter", False), Var("fail_at_step", "Integer", "parameter", -1),
    Var("fail_terminate", "Boolean", "parameter", False), Var("u", "Real", "input", 0.0),
    Var("y", "Real", "output", depends=("u",)), Var("steps", "Integer", "output")))
FEEDTHROUGH3 = Model("Feedthrough3", 3, "feedthrough3.c", (
    Var("fail_init", "Boolean", "parameter", False), *_pairs(True)))
CLOCKED3 = dataclasses.replace(FEEDTHROUGH3, name="Clocked3", extra=(Var("tick", "Clock", "input"),))
MODELS = (COUNTER, FEEDTHROUGH2, FAULTY, FEEDTHROUGH3, CLOCKED3)


def _c_value(var):
    if var.type in ("Boolean",):
        return "1" if var.start else "0"
    if var.type in ("Real", "Float64", "Float32"):
        return repr(float(var.start))
    return f"{var.start}{'u' if var.type.startswith('U') else ''}{'LL' if '64' in var.type else ''}"


def _c_bytes(data):
    return '"' + "".join(f"\\x{b:02x}" for b in data) + '"'


def header(model):
    """``model.h``: NV, the VR_* value references, VTYPES, VCAUSES, MODEL_GUID and START(m)."""
    lines = [f"#define MODEL_GUID {json.dumps(model.guid)}", f"#define NV {len(model.variables)}"]
    lines += [f"#define VR_{v.name} {k}" for k, v in enumerate(model.variables)]
    lines.append(f"static const char VTYPES[NV] = {{{', '.join(repr(_CODES[v.type]) for v in model.variables)}}};")
    lines.append(f"static const char VCAUSES[NV] = {{{', '.join(repr(v.causality[0]) for v in model.variables)}}};")
    starts = []
    for k, v in enumerate(model.variables):
        if v.type == "String":  # every String slot holds a string, "" without a start
            starts.append(f"set_string(&(m)->s[{k}], {json.dumps(v.start or '')});")
        elif v.type == "Binary":
            data = v.start or b""
            starts.append(f"set_binary((m), {k}, (const fmi3Byte *){_c_bytes(data)}, {len(data)});")
        elif v.start is not None:
            starts.append(f"(m)->{_FIELDS[v.type]}[{k}] = {_c_value(v)};")
    lines.append("#define START(m) do { " + " ".join(starts) + " } while (0)")
    return "\n".join(lines) + "\n"


def _start_text(start):
    """A start value as a model description writes it."""
    if isinstance(start, bool):
        return "true" if start else "false"
    return start.hex() if isinstance(start, bytes) else str(start)


def description(model):
    """The model description of a spec, FMI 2.0 or 3.0."""
    variables, names = model.variables + model.extra, [v.name for v in model.variables + model.extra]
    if model.fmi == 2:
        rows = []
        for k, v in enumerate(variables):
            variability = ' variability="fixed"' if v.causality == "parameter" else (
                ' variability="discrete"' if v.type != "Real" else "")
            start = f' start={quoteattr(_start_text(v.start))}' if v.start is not None else ""
            unit = f' unit="{v.unit}"' if v.unit else ""
            rows.append(f'<ScalarVariable name="{v.name}" valueReference="{k}" causality="{v.causality}"'
                        f'{variability}><{v.type}{start}{unit}/></ScalarVariable>')
        outputs = [f'<Unknown index="{k + 1}" dependencies="{" ".join(str(names.index(d) + 1) for d in v.depends)}"/>'
                   for k, v in enumerate(variables) if v.causality == "output"]
        initial = [f'<Unknown index="{k + 1}"/>' for k, v in enumerate(variables) if v.causality == "output"]
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
                f'modelName="{model.name}" guid="{model.guid}" generationTool="flexcosim tests (C)" '
                f'variableNamingConvention="flat">\n<CoSimulation modelIdentifier="{model.name}" '
                f'canHandleVariableCommunicationStepSize="true"/>\n'
                f'<UnitDefinitions><Unit name="m"/></UnitDefinitions>\n'
                f'<ModelVariables>\n' + "\n".join(rows) + "\n</ModelVariables>\n<ModelStructure><Outputs>"
                + "".join(outputs) + "</Outputs><InitialUnknowns>" + "".join(initial)
                + "</InitialUnknowns></ModelStructure>\n</fmiModelDescription>\n")
    rows = ['<Float64 name="time" valueReference="1000" causality="independent" variability="continuous"/>']
    for k, v in enumerate(variables):
        vr = 100 + k if v in model.extra else k
        if v.type == "Clock":
            rows.append(f'<Clock name="{v.name}" valueReference="{vr}" causality="input" '
                        f'intervalVariability="constant" intervalDecimal="0.1"/>')
            continue
        variability = ' variability="fixed"' if v.causality == "parameter" else (
            ' variability="discrete"' if not v.type.startswith("Float") else "")
        unit = f' unit="{v.unit}"' if v.unit else ""
        start = _start_text(v.start)
        inline = f' start={quoteattr(start)}' if v.start is not None and v.type not in ("String", "Binary") else ""
        inner = f'<Start value={quoteattr(start)}/>' if v.start is not None and v.type in ("String", "Binary") else ""
        rows.append(f'<{v.type} name="{v.name}" valueReference="{vr}" causality="{v.causality}"{variability}'
                    f'{unit}{inline}>{inner}</{v.type}>')
    outputs = [f'<Output valueReference="{k}" dependencies="{" ".join(str(names.index(d)) for d in v.depends)}"/>'
               for k, v in enumerate(variables) if v.causality == "output"]
    initial = [f'<InitialUnknown valueReference="{k}"/>' for k, v in enumerate(variables) if v.causality == "output"]
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" modelName="{model.name}" '
            f'instantiationToken="{model.guid}" generationTool="flexcosim tests (C)">\n<CoSimulation '
            f'modelIdentifier="{model.name}" canHandleVariableCommunicationStepSize="true"/>\n'
            f'<UnitDefinitions><Unit name="m"/></UnitDefinitions>\n<ModelVariables>\n' + "\n".join(rows)
            + "\n</ModelVariables>\n<ModelStructure>" + "".join(outputs)
            + "".join(initial)
            + "</ModelStructure>\n</fmiModelDescription>\n")


_TYPEDEF = re.compile(r"typedef\s+([\w\s\*]+?)\s*\b(fmi[23]\w+)TYPE\s*\((.*?)\);", re.S)


def stubs(fmi, defined, headers):
    """A definition for every function of the standard's ``fmi<N>FunctionTypes.h`` not in ``defined``."""
    text = (headers / f"fmi{fmi}FunctionTypes.h").read_text()
    out = []
    for returns, name, params in _TYPEDEF.findall(text):
        if name in defined:
            continue
        first = re.findall(r"(\w+)\s*$", params.split(",")[0].strip())[0]
        body = "return unsupported(%s, \"%s\");" % (first, name) if returns.strip().endswith("Status") else \
            "return NULL;"
        out.append(f"{returns} {name}({' '.join(params.split())}) {{ {body} }}")
    return "\n".join(out) + "\n"


def headers_dir():
    """fmpy's copy of the FMI 2.0 and 3.0 headers."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def build(model, folder):
    """Compile ``model`` and pack it as ``folder/<name>.fmu``; returns its path."""
    work = Path(folder) / f"{model.name}.build"
    binaries = work / "fmu" / "binaries" / PLATFORMS[model.fmi]
    binaries.mkdir(parents=True)
    (work / "model.h").write_text(header(model))
    source = (SOURCES / model.source).read_text()
    base = (SOURCES / f"fmi{model.fmi}_base.h").read_text()
    defined = set(re.findall(rf"^\w[\w\s\*]*?\b(fmi{model.fmi}\w+)\(", base, re.M))
    defined |= set(re.findall(r"^(?:GETTER|SETTER)\((fmi2\w+)", base, re.M))
    defined |= {f"fmi3{way}{kind}" for kind in re.findall(r"^ACCESSORS\((\w+)", base, re.M) for way in ("Get", "Set")}
    (work / "stubs.c").write_text(stubs(model.fmi, defined, headers_dir()))
    (work / "model.c").write_text(source + '\n#include "stubs.c"\n')
    (work / f"fmi{model.fmi}_base.h").write_text(base)
    library = binaries / f"{model.name}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-I", str(work), "-I", str(headers_dir()),
                    "-o", str(library), str(work / "model.c")], check=True, capture_output=True, text=True)
    (work / "fmu" / "modelDescription.xml").write_text(description(model))
    fmu = Path(folder) / f"{model.name}.fmu"
    with zipfile.ZipFile(fmu, "w") as archive:
        for path in sorted((work / "fmu").rglob("*")):
            archive.write(path, path.relative_to(work / "fmu"))
    shutil.rmtree(work)
    return fmu


def build_all(folder):
    """Every model of :data:`MODELS`, built into ``folder``: name -> ``.fmu`` path."""
    return {model.name: build(model, folder) for model in MODELS}
