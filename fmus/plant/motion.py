"""One communication step of the plant: eq. ``sys`` as published, or with friction and its located switches.

Without friction the step is the error-controlled DOPRI5 of eq. ``sys`` (:func:`fmus.numerics.dopri5_integrate`),
unchanged. With friction on a motor (``F_s > 0``) the plant is a hybrid system: its right-hand side
depends on the mode of each motor (stuck, or slipping one way; :mod:`.friction`).
:func:`fmus.numerics.dopri5_hybrid` integrates it with the same tableau and error control, evaluates
the event functions after every accepted internal step, locates a sign change on the step's
continuous extension (order 4) with a bracketing root finder (Illinois regula falsi, bisection as
its safeguard) to ``event_tol`` in time, cuts the step there, switches the mode and goes on. So a
stuck motor is exactly at rest for as long as it is stuck, and breaks away at the located time.
"""
import math

from ..numerics import dopri5_hybrid, dopri5_integrate
from . import flexjoint, friction


def derivatives(P, x, held):
    """The right-hand side with friction, ``held = (tau, mode)``: :func:`fmus.plant.flexjoint.derivatives_in_mode`."""
    return flexjoint.derivatives_in_mode(P, x, held[0], held[1])


def events(P, x, held):
    """The event functions of the motors, ``held = (tau, mode)``: :func:`friction.event` (1 for a motor without friction).

    Parameters
    ----------
    P : PlantParameters
    x : sequence of float
        The state.
    held : tuple
        The torques over the step [N m] and the mode (its buffer).

    Returns
    -------
    tuple of float
        Per motor, >= 0 while its mode holds.
    """
    (T1, T2), mode = flexjoint.other_torques(P, x, held[0]), held[1]
    return (friction.event(mode[0], x[6], T1, P.F_s1) if P.F_s1 > 0.0 else 1.0,
            friction.event(mode[1], x[7], T2, P.F_s2) if P.F_s2 > 0.0 else 1.0)


def switch(P, x, held, g):
    """At the events ``g[i] < 0``: a slipping motor is set at rest (``p_m = 0``); then it takes :func:`friction.at_rest`.

    ``x`` and the mode in ``held = (tau, mode)`` change in place. Components of ``x`` beyond the
    plant's eight pass through untouched.
    """
    (T1, T2), mode = flexjoint.other_torques(P, x, held[0]), held[1]
    if g[0] < 0.0:
        _switch_motor(x, mode, 0, T1, P.F_s1)
    if g[1] < 0.0:
        _switch_motor(x, mode, 1, T2, P.F_s2)


def _switch_motor(x, mode, i, T, F_s):
    if mode[i] != friction.STUCK:  # its velocity has reached zero
        x[6 + i] = 0.0
    mode[i] = friction.at_rest(T, F_s)


def buffers(n):
    """Fresh buffers for :func:`step` of a state of length ``n``: ``(z, x_new, dense)``."""
    return [0.0] * n, [0.0] * n, tuple([0.0] * n for _ in range(5))


def step(P, x, tau, mode, duration, tol, h_start, z, x_new, dense):
    """Advance the plant over one communication step with the torques ``tau`` held.

    Without friction (``F_s1 = F_s2 = 0``) this is :func:`fmus.numerics.dopri5_integrate` of
    :func:`fmus.plant.flexjoint.derivatives`, exactly as before friction existed. With friction, the
    step starts in :func:`fmus.plant.flexjoint.settled_mode` and :func:`fmus.numerics.dopri5_hybrid`
    locates the stick/slip switches inside it (:func:`derivatives`, :func:`events`, :func:`switch`).

    Parameters
    ----------
    P : PlantParameters
    x : sequence of float
        The state at the start; overwritten.
    tau : tuple of float
        The applied torques [N m].
    mode : sequence of float
        The mode the last step ended in; changed in place to the mode at the end.
    duration : float
        The step [s].
    tol : Tolerances
        The integrator's tolerances.
    h_start : float
        The internal step proposal [s] of the last step.
    z, x_new : sequence of float
        Buffers of the length of ``x`` (:func:`buffers` makes them).
    dense : tuple
        Five more, for the continuous extension of a step with friction.

    Returns
    -------
    x : sequence of float
        The state at the end: one of the buffers ``x`` and ``x_new``.
    h_next : float
        The internal step proposal for the next step.
    spare : sequence of float
        The other buffer.
    """
    if not flexjoint.has_friction(P):
        return dopri5_integrate(flexjoint.derivatives, P, tau, x, duration, tol.rtol, tol.atol, h_start, z, x_new,
                                math.inf, tol.max_steps)
    mode[0], mode[1] = flexjoint.settled_mode(P, x, tau, mode)
    return dopri5_hybrid(derivatives, events, switch, P, (tau, mode), x, duration, tol, h_start, z, x_new, dense)
