"""The paper's three passivity-based controllers: laws and FMU glue.

Every law module exposes the same interface, which the FMU glue, the
reference simulator and the linear analysis use:

- ``Parameters``: frozen dataclass of the gains and the set point;
- ``INPUT_SIGNALS``, ``STATE_SIGNALS``: the measured plant outputs and the
  controller states as :class:`fmus.signals.Signal` (name, unit, description);
  ``INPUTS`` and ``STATES`` are their names, in order (states may be empty);
- ``equilibrium_states(P)``: the states at the closed-loop equilibrium q = q_*;
- ``control(P, x_c, y)``: the current command ``(i_m1, i_m2)`` [A];
- ``state_derivative(P, x_c, y)``: ``dx_c/dt`` (list, may be empty);
- ``storage(P, x_c, y)``: H_c, the controller's part of the closed-loop storage;
- ``FEEDTHROUGH``: for ``i_m1``, ``i_m2`` and ``H_c``, the names of the inputs that
  ``control`` and ``storage`` read (direct feedthrough);
- ``gain_conditions(P, plant)``: the proposition's conditions as margins.

A law that can estimate its velocities (the PI-PBC) also gives
``VELOCITY_SIGNALS``, the velocities it uses, which the FMU reports after H_c
(``control`` takes them as the last entries of ``y``), and
``used_inputs(P)``, the inputs it reads with parameters ``P``.

:mod:`fmus.controller.interface` assembles the output vector from these and
declares the observer's options.
"""
