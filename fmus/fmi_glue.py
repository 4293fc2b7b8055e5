"""FMI glue shared by the four FMUs: variables with units, FMU state, errors.

The same glue serves FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3): the
builder bundles ``fmi2_backend.py`` or ``fmi3_backend.py`` as
``fmi_backend``, which supplies the runtime's classes and its way of writing
units. :class:`GlueSlave` declares every variable once with its unit and
description, and ``get/setFMUstate`` save every attribute named in
``state_attributes`` (the runtimes save only registered variables).

No Python exception may leave an FMI call: pythonfmu 0.7.0 reports it as
fmi2Fatal after releasing the slave object, and releases it again in
fmi2FreeInstance, which crashes the host. So bad parameters are logged with
status fmi2Error at exitInitializationMode, and every later doStep is refused
with fmi2Discard, naming the problem again.
"""
import copy
import dataclasses

from . import fmi_backend as fmi
from .controller import interface
from .numerics import euler_step, rk4_integrate

Causality, Status = fmi.Causality, fmi.Status


class GlueSlave(fmi.Slave):
    """Base slave: declaration helpers, units and complete FMU state."""

    author = "flexcosim"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.state_attributes = []
        self._units = []
        self.failure = ""
        self._cache_key, self._cache = None, None
        self._revision = 0  # bumped whenever the internal state changes, for :meth:`cached`
        fmi.declare_time(self)

    def declare(self, name, causality, unit, description, getter=None, start=None):
        """Register a Real variable; outputs are ``initial=exact`` (fmpy validate wants it)."""
        kwargs = dict(causality=causality, description=description, getter=getter)
        if causality == Causality.parameter:
            kwargs["variability"] = fmi.Variability.fixed
        elif causality == Causality.output:
            kwargs["initial"] = fmi.Initial.exact
        if getter is None:
            setattr(self, name, float(start))
            self.state_attributes.append(name)
        self.register_variable(fmi.Float(name, unit, **kwargs))
        if unit and unit not in self._units:
            self._units.append(unit)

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
                                 start=f.default)

    def declare_signals(self, signals, causality, getter=None):
        """Register signals (:class:`fmus.signals.Signal`); outputs read ``getter(k)`` for the k-th."""
        for k, signal in enumerate(signals):
            read = None if getter is None else (lambda k=k: getter(k))
            self.declare(signal.name, causality, signal.unit, signal.description, getter=read,
                         start=None if read else 0.0)

    def build_parameters(self, parameter_class):
        """The parameter dataclass from the current values; a bad value raises ParameterError."""
        return parameter_class(**{f.name: getattr(self, f.name) for f in dataclasses.fields(parameter_class)})

    def cached(self, key, compute):
        """``compute()``, recomputed only when ``key`` changes: each output is computed once per state change."""
        if key != self._cache_key:
            self._cache_key, self._cache = key, compute()
        return self._cache

    def configure(self):
        """Validate parameters and set up the internal state (subclasses); may raise ParameterError."""

    def advance(self, current_time, step_size):
        """Advance the model over one communication step (subclasses)."""
        raise NotImplementedError

    def exit_initialization_mode(self):
        self._revision += 1
        try:
            self.configure()
        except Exception as error:  # see the module docstring
            self.failure = f"{self.instance_name}: {error}"
            self.log(self.failure, Status.error)

    def do_step(self, current_time, step_size):
        if self.failure:
            self.log(f"doStep refused: {self.failure}", Status.discard)
            return False
        try:
            self.advance(current_time, step_size)
            self._revision += 1
        except Exception as error:  # see the module docstring
            self.log(f"doStep at t = {current_time!r} failed: {error}", Status.discard)
            return False
        fmi.step_done(self, current_time, step_size)
        return True

    def to_xml(self, model_options=dict()):  # noqa: B006 - signature of pythonfmu
        return fmi.model_description(self, self._units, lambda: super(GlueSlave, self).to_xml(model_options))

    def _get_fmu_state(self):
        return {name: copy.deepcopy(getattr(self, name)) for name in self.state_attributes}

    def _set_fmu_state(self, state):
        for name, value in state.items():
            setattr(self, name, copy.deepcopy(value))
        self._revision += 1
        try:
            self.after_state_restored()
        except Exception as error:  # see the module docstring
            self.failure = f"{self.instance_name}: restored state is invalid: {error}"
            self.log(self.failure, Status.error)

    def after_state_restored(self):
        """Recompute whatever derives from the saved attributes (hook)."""


class ControllerSlave(GlueSlave):
    """A controller FMU around a law module of :mod:`fmus.controller`.

    Outputs are computed from the current inputs and states when they are
    read (direct feedthrough), once per change of either. ``do_step``
    advances the states over the step with the inputs held, as
    ``observer_method`` says.
    """

    law = None  # the law module, set by each FMU class

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        law = self.law
        self.declare_parameters(*interface.fmu_parameters(law))
        self._P = law.Parameters()
        self.declare_signals(law.INPUT_SIGNALS, Causality.input)
        self.x_c = [0.0] * len(law.STATES)
        self.state_attributes.append("x_c")
        self.declare_signals(interface.output_signals(law), Causality.output, getter=lambda k: self.outputs()[k])

    def measurements(self):
        return [getattr(self, name) for name in self.law.INPUTS]

    def outputs(self):
        y = self.measurements()
        return self.cached((self._revision, *y), lambda: interface.outputs(self.law, self._P, self.x_c, y))

    def configure(self):
        self._P = self.build_parameters(self.law.Parameters)
        for options in interface.options(self.law):
            self.build_parameters(options)

    def after_state_restored(self):
        self._P = self.build_parameters(self.law.Parameters)

    def advance(self, current_time, step_size):
        if not self.law.STATES:
            return
        y = self.measurements()
        f = lambda x: self.law.state_derivative(self._P, x, y)  # noqa: E731
        if self.observer_method == "euler":
            self.x_c = euler_step(f, self.x_c, step_size)
        else:
            self.x_c = rk4_integrate(f, self.x_c, step_size, self.max_step)
