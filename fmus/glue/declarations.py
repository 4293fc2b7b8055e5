"""The variables of an FMU, each declared once with its unit and description.

Parameters come from the fields of parameter dataclasses (:mod:`fmus.parameters`), inputs and
outputs from signals (:mod:`fmus.signals`). Every unit must be one of :data:`fmus.units.BASE_UNITS`;
the units used are collected for the model description's ``UnitDefinitions``
(:mod:`fmus.glue.description`). A variable without a getter is an attribute of the instance
and part of its FMU state.
"""
import dataclasses

from .. import fmi_backend as fmi
from .. import units
from ..signals import INPUT_START

Causality = fmi.Causality


class Declarations:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: declare parameters, inputs and outputs.

    Its attributes, set up by ``GlueSlave.__init__``: ``_units`` (each unit once, in the order first
    used) and ``_output_names`` (in the order of declaration).
    """

    def declare(self, name, causality, unit, description, getter=None, start=None, setter=None, minimum=None):
        """Register a Real variable; outputs are ``initial=exact`` (fmpy validate wants it).

        ``minimum`` is the ``min`` it declares. A unit is refused unless :data:`fmus.units.BASE_UNITS`
        defines it (:class:`fmus.units.UnknownUnitError`).
        """
        if unit:
            units.base_unit(unit)
        kwargs = dict(causality=causality, description=description, getter=getter, minimum=minimum)
        if setter is not None:
            kwargs["setter"] = setter
        if causality == Causality.parameter:
            kwargs["variability"] = fmi.Variability.fixed
        elif causality == Causality.output:
            kwargs["initial"] = fmi.Initial.exact
            self._output_names.append(name)
        if getter is None:
            setattr(self, name, float(start))
            self.state_attributes.append(name)
        variable = fmi.Float(name, unit, **kwargs)
        self.register_variable(variable)
        if unit and unit not in self._units:
            self._units.append(unit)
        return variable.value_reference

    def declare_string(self, name, description, start):
        """Register a fixed String parameter."""
        setattr(self, name, start)
        self.state_attributes.append(name)
        self.register_variable(
            fmi.String(name, causality=Causality.parameter, variability=fmi.Variability.fixed,
                       description=description)
        )

    def declare_parameters(self, *parameter_classes):
        """Register every field of parameter dataclasses as a fixed parameter (String for a choice)."""
        for parameter_class in parameter_classes:
            for f in dataclasses.fields(parameter_class):
                if isinstance(f.default, str):
                    self.declare_string(f.name, f.metadata["description"], f.default)
                else:
                    self.declare(f.name, Causality.parameter, f.metadata["unit"], f.metadata["description"],
                                 start=f.default, minimum=f.metadata.get("minimum"))

    def declare_signals(self, signals, causality):
        """Register signals (:class:`fmus.signals.Signal`): inputs, or the outputs of ``compute_outputs``."""
        for each in signals:
            if causality == Causality.output:
                k = len(self._output_names)  # its position in compute_outputs
                vr = self.declare(each.name, causality, each.unit, each.description, getter=lambda k=k: self.output(k))
                self._output_index[vr] = k
            else:  # setting an input invalidates the outputs
                vr = self.declare(each.name, causality, each.unit, each.description, start=INPUT_START,
                                  setter=lambda value, name=each.name: self._set_input(name, value))
                self._input_index[vr] = each.name

    def build_parameters(self, parameter_class, values=None):
        """The parameter dataclass from ``values`` (default: the current ones); a bad value raises ParameterError."""
        values = vars(self) if values is None else values
        return parameter_class(**{f.name: values[f.name] for f in dataclasses.fields(parameter_class)})
