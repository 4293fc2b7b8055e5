"""ControllerSlave: the FMU glue that every controller shares, around a law module of :mod:`fmus.controller`.

Its variables, units, options and FMU state come from the law's declarations
(:mod:`fmus.controller.interface`); a controller FMU class names only its ``law`` and ``description``.
"""
import functools
import operator

from ..glue.slave import Causality, GlueSlave, Status
from ..numerics import euler_step, rk4_integrate
from . import interface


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
        self._read_measurements = operator.attrgetter(*law.INPUTS)  # the inputs, in the law's order, as a tuple
        self.x_c = [0.0] * len(law.STATES)
        self.state_attributes.append("x_c")
        self.declare_signals(interface.output_signals(law), Causality.output)
        self.feedthrough = interface.feedthrough(law)

    def measurements(self):
        return list(self._read_measurements(self))

    def compute_outputs(self):
        return interface.outputs(self.law, self._P, self.x_c, self.measurements())

    def output_groups(self):
        return tuple((len(signals), functools.partial(self._law_outputs, compute))
                     for signals, compute in interface.output_groups(self.law))

    def _law_outputs(self, compute):
        return compute(self._P, self.x_c, self.measurements())

    def configure(self):
        self._P = self.build_parameters(self.law.Parameters)
        for options in interface.options(self.law):
            self.build_parameters(options)

    def derived(self, values):
        for options in interface.options(self.law):
            self.build_parameters(options, values)
        return {"_P": self.build_parameters(self.law.Parameters, values)}

    def advance(self, current_time, step_size):
        if not self.law.STATES:
            return {}, Status.ok
        y, state_derivative, P = self.measurements(), self.law.state_derivative, self._P

        def f(x):
            return state_derivative(P, x, y)

        if self.observer_method == "euler":
            return {"x_c": euler_step(f, self.x_c, step_size)}, Status.ok
        return {"x_c": rk4_integrate(f, self.x_c, step_size, self.max_step)}, Status.ok
