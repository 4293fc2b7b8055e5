"""FMI 2.0 through pythonfmu 0.7: what :mod:`fmus.glue` needs from an FMI runtime.

The builder bundles this file, or :mod:`fmus.fmi3_backend`, into an FMU as
``fmi_backend.py``; the glue is the same for both versions.
"""
import math

from pythonfmu import Fmi2Causality as Causality  # noqa: F401
from pythonfmu import Fmi2Initial as Initial  # noqa: F401
from pythonfmu import Fmi2Slave as Slave  # noqa: F401
from pythonfmu import Fmi2Variability as Variability  # noqa: F401
from pythonfmu import Real, String  # noqa: F401
from pythonfmu.enums import Fmi2Status as Status  # noqa: F401


class Float(Real):
    """A Real variable that writes its ``unit``, its ``min``, and its start value as the shortest exact repr."""

    def __init__(self, name, unit, minimum=None, **kwargs):
        super().__init__(name, **kwargs)
        self.unit, self.minimum = unit, minimum

    def to_xml(self):
        node = super().to_xml()
        real = node.find("Real")
        if self.unit:
            real.set("unit", self.unit)
        if self.minimum is not None:
            real.set("min", repr(float(self.minimum)))
        if self.start is not None:
            real.set("start", repr(float(self.start)))
        return node


#: The attribute of fmiModelDescription that names the FMU's build: the GUID.
TOKEN_ATTRIBUTE = "guid"

#: What a doStep returns for each severity. pythonfmu 0.7.0 turns a true result into fmi2OK and a false
#: one into fmi2Discard; it has no way for a slave to return fmi2Warning or fmi2Error (an exception
#: gives fmi2Fatal and crashes the host later). So pythonfmu's binary returns fmi2OK for a step with a
#: warning and fmi2Discard for a refused one; the FMU's loader (orchestrator/fmu/loader) raises them to
#: the status of the message the step logged: fmi2Warning, and fmi2Error for a refused step.
STEP_RESULTS = {Status.ok: True, Status.warning: True, Status.discard: False, Status.error: False}

#: The value getters pythonfmu calls, with the value a getter returns for a variable it cannot read.
REAL_GETTER, REAL_TYPE = "get_real", Real  # the getter that the glue speeds up, and its type
GETTERS = {"get_real": math.nan, "get_integer": 0, "get_boolean": False, "get_string": ""}
#: The setter of the Real values: the glue writes the Real inputs straight into the instance.
REAL_SETTER = "set_real"
#: The value setters pythonfmu calls.
SETTERS = ("set_real", "set_integer", "set_boolean", "set_string")


def declare_time(slave):
    """FMI 2.0 has no independent variable to declare."""


def step_done(slave, current_time, step_size):
    """What to record after a step: nothing in FMI 2.0 (an empty dict)."""
    return {}


def model_description(slave, feedthrough, to_xml):
    """``to_xml()`` with the outputs' ``dependencies`` (the glue adds the rest: units, DefaultExperiment...).

    pythonfmu 0.7 writes none, and an output without ``dependencies`` depends on every input.
    ``feedthrough`` maps each output name to the input names it depends on at the same instant;
    FMI 2.0 names them by their 1-based index in ModelVariables. pythonfmu writes no InitialUnknowns
    (every output is ``initial=exact``, so none is an initial unknown), so only the Outputs carry them.
    """
    root = to_xml()
    index = {v.get("name"): k for k, v in enumerate(root.find("ModelVariables"), start=1)}
    name = {k: n for n, k in index.items()}
    for unknown in root.iterfind("ModelStructure/Outputs/Unknown"):
        _set_dependencies(unknown, [index[i] for i in feedthrough[name[int(unknown.get("index"))]]])
    return root


def _set_dependencies(unknown, indices):
    """Write ``dependencies`` in ascending order (as FMI 2.0 asks) and, for a non-empty list, its kinds."""
    unknown.set("dependencies", " ".join(map(str, sorted(indices))))
    if indices:  # one kind per dependency; "dependent": no particular structure
        unknown.set("dependenciesKind", " ".join(["dependent"] * len(indices)))
