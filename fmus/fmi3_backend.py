"""FMI 3.0 through pythonfmu3: what :mod:`fmus.glue` needs from an FMI runtime.

The builder bundles this file, or :mod:`fmus.fmi2_backend`, into an FMU as
``fmi_backend.py``; the glue is the same for both versions.
"""
import math

from pythonfmu3 import Fmi3Causality as Causality  # noqa: F401
from pythonfmu3 import Fmi3Initial as Initial  # noqa: F401
from pythonfmu3 import Fmi3Slave as Slave  # noqa: F401
from pythonfmu3 import Fmi3Variability as Variability  # noqa: F401
from pythonfmu3 import Fmi3StepResult, Float64, String  # noqa: F401
from pythonfmu3.enums import Fmi3Status as Status  # noqa: F401

#: The attribute of fmiModelDescription that names the FMU's build (FMI 3.0's GUID).
TOKEN_ATTRIBUTE = "instantiationToken"

#: What a doStep returns for each severity: pythonfmu3 returns the ``status`` of the result as it is.
STEP_RESULTS = {status: Fmi3StepResult(status=status)
                for status in (Status.ok, Status.warning, Status.discard, Status.error)}

#: The value getters pythonfmu3 calls, with the value a getter returns for a variable it cannot read.
REAL_GETTER, REAL_TYPE = "get_float64", Float64  # the getter that the glue speeds up, and its type
GETTERS = {"get_float64": math.nan, "get_int32": 0, "get_int64": 0, "get_uint64": 0, "get_boolean": False,
           "get_string": ""}
#: The setter of the Real values: the glue writes the Real inputs straight into the instance.
REAL_SETTER = "set_float64"
#: The value setters pythonfmu3 calls.
SETTERS = ("set_float64", "set_int32", "set_int64", "set_uint64", "set_boolean", "set_string")


class Float(Float64):
    """A Float64 variable that writes its ``min``, and its start value as the shortest exact repr."""

    def __init__(self, name, unit, minimum=None, **kwargs):
        super().__init__(name, unit=unit or None, **kwargs)
        self.minimum = minimum

    def to_xml(self):
        node = super().to_xml()
        if self.minimum is not None:
            node.set("min", repr(float(self.minimum)))
        if self.start is not None:
            node.set("start", repr(float(self.start)))
        return node


def declare_time(slave):
    """FMI 3.0 requires the independent variable: ``time``, the end of the last step."""
    slave.declare("time", Causality.independent, "s", "Simulation time at the end of the last step", start=0.0)


def step_done(slave, current_time, step_size):
    """What to record after a step: the independent variable at the end of the step."""
    return {"time": current_time + step_size}


def model_description(slave, feedthrough, to_xml):
    """``to_xml()`` with the outputs' ``dependencies`` (the glue adds the rest: units, DefaultExperiment...).

    No unit is registered with pythonfmu3, whose ``BaseUnit`` would declare it dimensionless: the glue
    writes the UnitDefinitions. pythonfmu3 writes no ``dependencies``, and an output without them
    depends on every known. ``feedthrough`` maps each output name to the input names it depends on
    at the same instant; FMI 3.0 names them by value reference. Of the other knowns, no output reads
    ``time``, and fixed parameters cannot change after initialisation, so none is listed (as the
    Reference FMUs do). pythonfmu3 writes an InitialUnknown only for an output that is not
    ``initial=exact``: ours are all exact.
    """
    root = to_xml()
    reference = {v.get("name"): int(v.get("valueReference")) for v in root.find("ModelVariables")}
    name = {vr: n for n, vr in reference.items()}
    for output in root.iterfind("ModelStructure/Output"):
        _set_dependencies(output, [reference[i] for i in feedthrough[name[int(output.get("valueReference"))]]])
    return root


def _set_dependencies(output, references):
    """Write ``dependencies`` (ascending) and, for a non-empty list, its kinds."""
    output.set("dependencies", " ".join(map(str, sorted(references))))
    if references:  # one kind per dependency; "dependent": no particular structure
        output.set("dependenciesKind", " ".join(["dependent"] * len(references)))
