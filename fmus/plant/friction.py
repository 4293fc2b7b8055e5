"""Motor friction with exact stick: the Stribeck law, the stick and slip modes, the switching rules.

Per motor, on top of the viscous ``D_m v_m`` of eq. ``sys``:

======  ===========================================================  =====
symbol  meaning                                                      unit
======  ===========================================================  =====
F_s     static (breakaway) friction torque                           N m
F_c     Coulomb friction torque, ``0 <= F_c <= F_s``                 N m
v_s     Stribeck velocity, > 0 where ``F_s > F_c``                   rad/s
v_m     motor velocity, ``p_m / I_m``                                rad/s
T       the other torques on the motor: ``k_s (q_l - q_m) + tau``    N m
F_f     the friction torque on the motor (it enters ``dp_m/dt``)     N m
d       the mode: 0 stuck, +1 or -1 slipping in that direction       1
======  ===========================================================  =====

- **Slip** (``d = +-1``): ``F_f = -d F(v_m)`` with the Stribeck curve
  ``F(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2)``, which equals
  ``-sign(v_m) F(v_m)`` while ``sign(v_m) = d``. The curve is even, so ``-d F(v)``
  extends smoothly past ``v_m = 0``: the integrator's stages and its continuous
  extension can cross zero without meeting a kink, and the crossing is an event.
- **Stick** (``d = 0``): ``v_m = p_m = 0`` exactly and ``dq_m/dt = dp_m/dt = 0``;
  friction holds the motor, ``F_f = -T``. It holds while ``|T| <= F_s``.

Switching (see :func:`event` and :func:`at_rest`):

- slip -> rest when ``d v_m`` reaches 0 (event function ``d p_m``); the motor is set
  at rest, ``p_m = 0``, and then sticks if ``|T| <= F_s``, else slips towards ``T``;
- stick -> slip as soon as ``|T| > F_s`` (event function ``F_s - |T|``), towards ``T``.

Why events and not a smooth law: a regularised friction such as ``F_s tanh(v / eps)``
gives a stuck motor a small velocity ``~ eps T / F_s`` under any torque, so it creeps
without bound. Here the modes are exact: a stuck motor's ``q_m`` and ``p_m`` are not
integrated at all, so they stay constant bit for bit. The switching times are located
inside a communication step by :func:`fmus.numerics.dopri5_hybrid`.
"""
import math

#: The mode of a stuck motor; a slipping one has its direction, +1.0 or -1.0.
STUCK = 0.0


def slip_magnitude(v, F_s, F_c, v_s):
    """The Stribeck curve ``F(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2)`` [N m], even in ``v``.

    Parameters
    ----------
    v : float
        Motor velocity [rad/s].
    F_s, F_c, v_s : float
        Breakaway and Coulomb torques [N m], Stribeck velocity [rad/s] (unused where ``F_s == F_c``).

    Returns
    -------
    float
        The magnitude of the slip friction, between ``F_c`` and ``F_s``.
    """
    if F_s == F_c:  # pure Coulomb: v_s plays no part (and may be 0)
        return F_c
    r = v / v_s
    return F_c + (F_s - F_c) * math.exp(-(r * r))  # a product, not r ** 2: see flexjoint.hamiltonian


def friction_torque(mode, v, T, F_s, F_c, v_s):
    """The friction torque ``F_f`` on a motor [N m].

    Parameters
    ----------
    mode : float
        :data:`STUCK` or the slip direction.
    v : float
        Motor velocity [rad/s].
    T : float
        The other torques on the motor [N m].
    F_s, F_c, v_s : float
        As in :func:`slip_magnitude`.

    Returns
    -------
    float
        Slipping: ``-d F(v)``. Stuck: ``-T`` clipped to ``[-F_s, F_s]``; the clip matters only at a
        communication point where a new command has already raised ``|T|`` above ``F_s``, which the
        next step starts by turning into slip (and ``-sign(T) F_s`` is then its friction).
    """
    if mode == STUCK:
        return -max(-F_s, min(F_s, T))
    return -mode * slip_magnitude(v, F_s, F_c, v_s)


def at_rest(T, F_s):
    """The mode of a motor at rest under the other torques ``T``: stuck while ``|T| <= F_s``, else slip towards T.

    Parameters
    ----------
    T : float
        The other torques on the motor [N m].
    F_s : float
        Breakaway torque [N m].

    Returns
    -------
    float
        :data:`STUCK`, or the sign of ``T``.
    """
    return STUCK if abs(T) <= F_s else math.copysign(1.0, T)


def settled(p_m, T, F_s):
    """The mode a motor starts a step in: from its momentum, or, at rest, from :func:`at_rest`.

    A step starts from a communication point where the command may have changed, so the mode is
    decided again: a motor at rest (``p_m == 0``: stuck, or just broken away) by :func:`at_rest`; a
    moving one slips in the direction of its velocity.

    Parameters
    ----------
    p_m : float
        Motor momentum [kg m^2/s].
    T : float
        The other torques on the motor [N m].
    F_s : float
        Breakaway torque [N m].

    Returns
    -------
    float
        The mode.
    """
    return at_rest(T, F_s) if p_m == 0.0 else math.copysign(1.0, p_m)


def event(mode, p_m, T, F_s):
    """The event function of a motor in ``mode``: >= 0 while the mode holds, < 0 once it has ended.

    Parameters
    ----------
    mode : float
        :data:`STUCK` or the slip direction.
    p_m : float
        Motor momentum [kg m^2/s].
    T : float
        The other torques on the motor [N m].
    F_s : float
        Breakaway torque [N m].

    Returns
    -------
    float
        Stuck: ``F_s - |T|`` (breakaway when < 0). Slipping in ``d``: ``d p_m`` (the velocity has
        passed zero when < 0).
    """
    return F_s - abs(T) if mode == STUCK else mode * p_m
