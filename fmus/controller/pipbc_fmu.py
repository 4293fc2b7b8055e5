"""FMU glue of the PI-PBC of Prop. 1.

Besides the rate inputs, the law can estimate its velocities from the angles
(``velocity_source``, see :mod:`fmus.controller.pi_pbc`). The estimator's
memory is FMU state: ``estimator_started``, ``q_prev``, ``h_prev`` and ``z_v``
(the fields of :class:`pi_pbc.Memory`), advanced by each ``doStep`` with the
angles held over it. With ``"measured"`` it stays as it started.
"""
from ..faults import StateError
from ..signals import ANGLES
from . import pi_pbc
from .slave import ControllerSlave

#: The FMU-state attribute of each field of :class:`pi_pbc.Memory`, in its order.
MEMORY_ATTRIBUTES = ("estimator_started", "q_prev", "h_prev", "z_v")
N_ANGLES = len(ANGLES)


class PiPbc(ControllerSlave):
    description = "PI-PBC of Prop. 1 (velocities measured or estimated from the angles), Wesselink, Borja, Scherpen"
    law = pi_pbc

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.__dict__.update(_attributes(pi_pbc.START))
        self.state_attributes += MEMORY_ATTRIBUTES
        self.finite_attributes.add("h_prev")  # a doStep's length; q_prev and z_v may be NaN, as x_c may

    def memory(self):
        return pi_pbc.Memory(*(getattr(self, name) for name in MEMORY_ATTRIBUTES))

    def measurements(self):
        y = super().measurements()
        q = y[:N_ANGLES]
        return q + list(pi_pbc.velocities(self._P, self.memory(), q, y[N_ANGLES:]))

    def derived(self, values):
        if values["estimator_started"] and not values["h_prev"] > 0.0:  # a doStep's length: the divisor
            raise StateError(f"h_prev = {values['h_prev']!r} must be > 0 once estimator_started is true")
        return super().derived(values)

    def advance(self, current_time, step_size):
        values, status = super().advance(current_time, step_size)
        if self._P.velocity_source != "measured":
            q = [getattr(self, s.name) for s in ANGLES]
            values.update(_attributes(pi_pbc.next_memory(self._P, self.memory(), q, step_size)))
        return values, status


def _attributes(memory):
    """The FMU-state attributes of a :class:`pi_pbc.Memory` (the FMU state is JSON: lists, not tuples)."""
    return {name: list(value) if isinstance(value, tuple) else value
            for name, value in zip(MEMORY_ATTRIBUTES, memory)}
