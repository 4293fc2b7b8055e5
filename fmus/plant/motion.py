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
from ..numerics import dopri5_hybrid, dopri5_integrate
from . import flexjoint, friction


def hybrid_system(P, tau):
    """The plant with friction as :func:`fmus.numerics.dopri5_hybrid` takes it, for constant torques ``tau``.

    Parameters
    ----------
    P : PlantParameters
    tau : tuple of float
        The applied torques over the step [N m].

    Returns
    -------
    f : callable
        ``f(mode, x)``: :func:`fmus.plant.flexjoint.derivatives_in_mode`.
    events : callable
        ``events(mode, x)``: :func:`friction.event` of each motor with friction.
    switch : callable
        ``switch(mode, x, hit)``: at the events ``hit``, a slipping motor is set at rest (``p_m = 0``);
        then each of them takes the mode of :func:`friction.at_rest`. Components of ``x`` beyond the
        plant's eight pass through untouched.
    """
    motors = flexjoint.frictions(P)

    def events(mode, x):
        T = flexjoint.other_torques(P, x, tau)
        return [friction.event(mode[i], x[6 + i], T[i], F_s) for i, F_s, _, _ in motors]

    def switch(mode, x, hit):
        T, mode, x = flexjoint.other_torques(P, x, tau), list(mode), list(x)
        for j in hit:
            i, F_s = motors[j][:2]
            if mode[i] != friction.STUCK:  # its velocity has reached zero
                x[6 + i] = 0.0
            mode[i] = friction.at_rest(T[i], F_s)
        return mode, x

    return (lambda mode, x: flexjoint.derivatives_in_mode(P, x, tau, mode)), events, switch


def step(P, x, tau, mode, duration, tol, h_start):
    """Advance the plant over one communication step with the torques ``tau`` held.

    Without friction (``F_s1 = F_s2 = 0``) this is :func:`fmus.numerics.dopri5_integrate` of
    :func:`fmus.plant.flexjoint.derivatives`, exactly as before friction existed. With friction, the
    step starts in :func:`fmus.plant.flexjoint.settled_mode` and :func:`fmus.numerics.dopri5_hybrid`
    locates the stick/slip switches inside it (:func:`hybrid_system`).

    Parameters
    ----------
    P : PlantParameters
    x : list of float
        The state at the start.
    tau : tuple of float
        The applied torques [N m].
    mode : sequence of float
        The mode the last step ended in.
    duration : float
        The step [s].
    tol : Tolerances
        The integrator's tolerances.
    h_start : float
        The internal step proposal [s] of the last step.

    Returns
    -------
    x : list of float
        The state at the end.
    h_next : float
        The internal step proposal for the next step.
    mode : list of float
        The mode at the end.
    """
    if not flexjoint.frictions(P):
        derivatives = flexjoint.derivatives
        f = lambda z: derivatives(P, z, tau)  # noqa: E731
        x, h_next = dopri5_integrate(f, x, duration, tol.rtol, tol.atol, h_start)
        return x, h_next, list(mode)
    f, events, switch = hybrid_system(P, tau)
    return dopri5_hybrid(f, events, switch, x, flexjoint.settled_mode(P, x, tau, mode), duration, tol, h_start)
