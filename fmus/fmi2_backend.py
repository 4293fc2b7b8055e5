"""FMI 2.0 through pythonfmu 0.7: what :mod:`fmus.fmi_glue` needs from an FMI runtime.

The builder bundles this file, or :mod:`fmus.fmi3_backend`, into an FMU as
``fmi_backend.py``; the glue is the same for both versions.
"""
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality as Causality  # noqa: F401
from pythonfmu import Fmi2Initial as Initial  # noqa: F401
from pythonfmu import Fmi2Slave as Slave  # noqa: F401
from pythonfmu import Fmi2Variability as Variability  # noqa: F401
from pythonfmu import Real, String  # noqa: F401
from pythonfmu.enums import Fmi2Status as Status  # noqa: F401


class Float(Real):
    """A Real variable that writes its ``unit``, and its start value as the shortest exact repr."""

    def __init__(self, name, unit, **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self):
        node = super().to_xml()
        real = node.find("Real")
        if self.unit:
            real.set("unit", self.unit)
        if self.start is not None:
            real.set("start", repr(float(self.start)))
        return node


def declare_time(slave):
    """FMI 2.0 has no independent variable to declare."""


def step_done(slave, current_time, step_size):
    """Nothing to record after a step in FMI 2.0."""


def model_description(slave, units, to_xml):
    """``to_xml()`` with a ``UnitDefinitions`` element for ``units`` (pythonfmu 0.7 writes none)."""
    root = to_xml()
    definitions = Element("UnitDefinitions")
    for unit in units:
        SubElement(definitions, "Unit", attrib={"name": unit})
    root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
    return root
