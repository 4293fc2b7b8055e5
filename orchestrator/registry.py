"""The one registry of flexcosim's models: what each FMU is and which equations stand behind it.

Adding a model means its equation module and its FMU glue module under
``fmus/``, one :class:`Model` entry in :data:`MODELS`, and a scenario that
uses it as a component. The
builder, the parameter resolution, the analysis, the references and the
experiments all read this table; nothing else lists models.
"""
import dataclasses
import types

from fmus import signals
from fmus.controller import interface, pi_pbc, sat_int_pbc, sat_pbc
from fmus.plant import flexjoint
from fmus.sensor import encoder

KINDS = ("plant", "controller", "sensor")


@dataclasses.dataclass(frozen=True)
class Model:
    """One FMU model of flexcosim.

    Attributes
    ----------
    name : str
        The FMU's model name (and the file name ``<name>.fmu``).
    kind : str
        ``"plant"``, ``"controller"`` or ``"sensor"``.
    fmu_module : str
        Module inside ``fmus`` that defines the slave class ``name``.
    equations : module
        The equation (plant, sensor) or law (controller) module the FMU runs.
    description : str
        One line for listings.
    """

    name: str
    kind: str
    fmu_module: str
    equations: types.ModuleType
    description: str

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind {self.kind!r} is not one of {', '.join(KINDS)}")

    @property
    def states(self):
        """Names of the model's internal states that it reports as outputs (a controller's x_c)."""
        return tuple(getattr(self.equations, "STATES", ()))

    @property
    def parameter_classes(self):
        """The dataclasses of every parameter the FMU declares (their fields, defaults and checks)."""
        if self.kind == "controller":
            return interface.fmu_parameters(self.equations)
        return self.equations.FMU_PARAMETERS

    @property
    def input_signals(self):
        """The FMU's inputs as :class:`fmus.signals.Signal`, in the order it declares them."""
        if self.kind == "controller":
            return self.equations.INPUT_SIGNALS
        return self.equations.INPUTS

    @property
    def output_signals(self):
        """The FMU's outputs as :class:`fmus.signals.Signal`, in the order it declares them."""
        if self.kind == "controller":
            return interface.output_signals(self.equations)
        return self.equations.OUTPUTS

    @property
    def feedthrough(self):
        """Direct feedthrough: output name -> tuple of the input names it depends on at the same instant.

        The equations module's ``FEEDTHROUGH`` (a controller's through
        :func:`fmus.controller.interface.feedthrough`), checked to name every output, in declaration
        order; an empty tuple: the output changes only in a step. The FMUs write it into their model
        description as ``dependencies``.
        """
        declared = interface.feedthrough(self.equations) if self.kind == "controller" else self.equations.FEEDTHROUGH
        inputs, outputs = signals.names(self.input_signals), signals.names(self.output_signals)
        return signals.checked_feedthrough(declared, inputs, outputs)

    @property
    def stateless(self):
        """True for a controller without states (it has no ``observer_method``)."""
        return not self.states


MODELS = {m.name: m for m in (
    Model("FlexJointPlant", "plant", "plant.flexjointplant_fmu", flexjoint, "the flexible-joint robot, eq. sys"),
    Model("PiPbc", "controller", "controller.pipbc_fmu", pi_pbc, "PI-PBC, Prop. 1"),
    Model("SatPbc", "controller", "controller.satpbc_fmu", sat_pbc, "saturated position-only PBC, Prop. 2"),
    Model("SatIntPbc", "controller", "controller.satintpbc_fmu", sat_int_pbc,
          "Prop. 2 with integral-like state, Prop. 3"),
    Model("Encoder", "sensor", "sensor.encoder_fmu", encoder, "incremental encoders: quantisation, noise, offset"),
)}


def model(name):
    """The registered :class:`Model` called ``name``, or None (a foreign FMU).

    Parameters
    ----------
    name : str
        A model name, or anything else (a path to a ``.fmu`` file gives None).

    Returns
    -------
    Model or None
    """
    return MODELS.get(name)


def names(kind=None):
    """Names of the registered models, optionally of one kind, in registry order.

    Parameters
    ----------
    kind : str, optional
        One of :data:`KINDS`.

    Returns
    -------
    list of str
    """
    return [m.name for m in MODELS.values() if kind is None or m.kind == kind]
