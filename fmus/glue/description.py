"""The model description: what the glue adds to the runtime's, alike for both FMI versions.

The runtime writes the variables; the backend (``fmi_backend.model_description``) the outputs'
``dependencies`` from the FMU class's ``feedthrough``; :func:`complete_description` the rest:
``UnitDefinitions``, :data:`DEFAULT_EXPERIMENT`, and the ``version`` and GUID that the build
passes. A rebuild of unchanged sources writes the same description.
"""
import os
from xml.etree.ElementTree import Element

from .. import fmi_backend as fmi
from .. import units
from ..numerics import Tolerances
from ..signals import checked_feedthrough

Causality = fmi.Causality

#: The experiment a tool runs by default: the paper's, 20 s in steps of 1 ms, at the plant integrator's
#: relative tolerance (a strict checker warns on a DefaultExperiment without one).
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.001",
                      "tolerance": repr(Tolerances().rtol)}
#: Set by the builder (orchestrator/fmu/build.py) for the run that writes the model description: the
#: model's ``version`` (flexcosim's version) and its GUID / instantiationToken (from the sources' digest).
VERSION_VARIABLE, TOKEN_VARIABLE = "FLEXCOSIM_MODEL_VERSION", "FLEXCOSIM_INSTANTIATION_TOKEN"


class ModelDescription:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: the model description the builder writes (``to_xml``)."""

    #: Output name -> the input names it depends on at the same instant, as the equations declare it (set
    #: by each FMU class); the model description's ``dependencies``. The build refuses one that misses an output.
    feedthrough: dict

    def to_xml(self, model_options=dict()):  # noqa: B006 - signature of pythonfmu
        inputs = [v.name for v in self.vars.values() if v.causality == Causality.input]
        feedthrough = checked_feedthrough(self.feedthrough, inputs, self._output_names)
        self._output_layout()  # groups that do not cover the outputs fail the build
        root = fmi.model_description(self, feedthrough,
                                     lambda: super(ModelDescription, self).to_xml(model_options))
        return complete_description(root, self._units)


def complete_description(root, declared_units):
    """Add to the runtime's model description what both FMI versions declare the same way.

    The ``UnitDefinitions`` (each unit with its SI exponents, :mod:`fmus.units`), the
    :data:`DEFAULT_EXPERIMENT`, and, where the builder passes them, the model's ``version`` and
    its GUID (``fmi_backend.TOKEN_ATTRIBUTE``). ``generationDateAndTime`` (optional) is dropped:
    a rebuild of unchanged sources writes the same description.

    Parameters
    ----------
    root : xml.etree.ElementTree.Element
        The runtime's ``fmiModelDescription``, changed in place.
    declared_units : list of str
        The units of the FMU's variables.

    Returns
    -------
    xml.etree.ElementTree.Element
        ``root``.
    """
    after = list(root).index(root.find("CoSimulation")) + 1
    root.insert(after, units.unit_definitions(declared_units))
    before = next(k for k, node in enumerate(root) if node.tag in ("VendorAnnotations", "ModelVariables"))
    root.insert(before, Element("DefaultExperiment", attrib=DEFAULT_EXPERIMENT))
    root.attrib.pop("generationDateAndTime", None)
    if os.environ.get(VERSION_VARIABLE):
        root.set("version", os.environ[VERSION_VARIABLE])
    if os.environ.get(TOKEN_VARIABLE):
        root.set(fmi.TOKEN_ATTRIBUTE, os.environ[TOKEN_VARIABLE])
    return root
