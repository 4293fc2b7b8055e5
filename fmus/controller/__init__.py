"""The paper's three passivity-based controllers: laws and FMU glue.

Every law module exposes the same interface, which the FMU glue, the
reference simulator and the linear analysis use:

- ``Parameters``: frozen dataclass of the gains and the set point;
- ``INPUTS``: names of the measured plant outputs, in order;
- ``STATES``: names of the controller states (may be empty);
- ``control(P, x_c, y)``: the current command ``(i_m1, i_m2)`` [A];
- ``state_derivative(P, x_c, y)``: ``dx_c/dt`` (list, may be empty);
- ``storage(P, x_c, y)``: H_c, the controller's part of the closed-loop storage;
- ``gain_conditions(P, plant)``: the proposition's conditions as margins.
"""
