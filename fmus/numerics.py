"""Fixed-input ODE integrators in plain Python (stdlib only), in a form that a compiler takes too.

The FMUs hold their inputs constant over a communication step (zero-order
hold), so every integration here is of an autonomous right-hand side
``f(P, x, aux) -> dx``: ``P`` the model's parameters, ``x`` the state, ``aux``
what the step holds (the torques, the measurements); ``dx`` is a tuple.

The batch engine (:mod:`orchestrator.batch`) compiles these very functions,
and the model functions they call, with numba. So they keep to what both
CPython and numba run the same way, to the last bit:

- a state is a mutable sequence of floats (a list in an FMU, an array in the
  batch), written into buffers that the caller gives (``z`` for the stages,
  ``out`` or ``x_new`` for a result) instead of new lists;
- a function is passed with its arguments, never as a closure;
- an error is raised with its numbers as arguments (:class:`IntegrationError`
  formats them), not as a formatted string;
- sums keep the order of the generic forms they replace, term by term.
"""
import dataclasses
import math

from .parameters import param, require


def euler_step(f, P, aux, x, h, out):
    """One explicit Euler step, ``out = x + h f(P, x, aux)``; ``out`` may be ``x`` itself.

    Returns
    -------
    sequence of float
        ``out``.
    """
    k = f(P, x, aux)
    for i in range(len(x)):
        out[i] = x[i] + h * k[i]
    return out


def rk4_step(f, P, aux, x, h, z, out):
    """One classical fourth-order Runge-Kutta step from ``x`` into ``out`` (which may be ``x``); ``z`` is scratch.

    Returns
    -------
    sequence of float
        ``out``.
    """
    n = range(len(x))
    half = 0.5 * h
    k1 = f(P, x, aux)
    for i in n:
        z[i] = x[i] + half * k1[i]
    k2 = f(P, z, aux)
    for i in n:
        z[i] = x[i] + half * k2[i]
    k3 = f(P, z, aux)
    for i in n:
        z[i] = x[i] + h * k3[i]
    k4 = f(P, z, aux)
    w1 = h / 6.0
    w2 = w1 * 2.0
    for i in n:
        out[i] = x[i] + w1 * k1[i] + w2 * k2[i] + w2 * k3[i] + w1 * k4[i]
    return out


def rk4_substeps(duration, max_step):
    """How many equal RK4 sub-steps :func:`rk4_integrate` takes over ``duration``.

    Parameters
    ----------
    duration : float
        The interval to integrate over [s].
    max_step : float
        The longest sub-step [s].

    Returns
    -------
    int
        ``ceil(duration / max_step)``, at least 1. A ratio that rounding puts up to 1e-9 above a
        whole number counts as that number: 0.0015 s in sub-steps of 0.0003 s is 5, not 6.
    """
    return max(1, math.ceil(duration / max_step - 1e-9))


def rk4_integrate(f, P, aux, x, duration, max_step, z, out):
    """Integrate over ``duration`` in :func:`rk4_substeps` equal RK4 sub-steps no longer than ``max_step``.

    Returns
    -------
    sequence of float
        ``out``, the state at the end (it may be ``x`` itself); ``z`` is scratch.
    """
    n = rk4_substeps(duration, max_step)
    h = duration / n
    for i in range(len(x)):
        out[i] = x[i]
    for _ in range(n):
        rk4_step(f, P, aux, out, h, z, out)
    return out


# Dormand-Prince 5(4) tableau (Dormand & Prince 1980), first-same-as-last.
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
# Difference between the 5th- and the embedded 4th-order weights.
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)


# Dense output of the same step, order 4 (Hairer, Norsett & Wanner, Solving ODEs I, sec. II.6; DOPRI5's CONTD5).
_D = (-12715105075 / 11282082432, 0.0, 87487479700 / 32700410799, -10690763975 / 1880347072,
      701980252875 / 199316789632, -1453857185 / 822651844, 69997945 / 29380423)


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Local error tolerances of :func:`dopri5_integrate`, and the time tolerance of :func:`dopri5_hybrid`."""

    rtol: float = param(1e-10, "1", "Relative tolerance of the DOPRI5 integrator", minimum=0.0)
    atol: float = param(1e-12, "1", "Absolute tolerance of the DOPRI5 integrator", minimum=0.0)
    event_tol: float = param(1e-12, "s", "Time tolerance of the located friction events (stick/slip switches)",
                            minimum=0.0)
    # like an ODE solver's mxstep: about 300 s of the plant's motion, a few seconds of work
    max_steps: float = param(100000.0, "1", "Most internal DOPRI5 steps (taken or rejected) in one communication "
                             "step; beyond it the step fails (take shorter steps, or raise this)", minimum=0.0)

    def __post_init__(self):
        require(self, ("rtol", "atol", "event_tol", "max_steps"))


class IntegrationError(ArithmeticError):
    """The adaptive integrator could not meet its tolerance: ``IntegrationError(what, t)`` says what, and where.

    ``what`` is :data:`NON_FINITE` or :data:`UNDERFLOW` with ``t`` the time into the interval [s],
    :data:`CHATTERING` with ``(t, max_switches, duration)``, or :data:`TOO_MANY_STEPS` with
    ``(t, max_steps, duration)``.
    """

    def __str__(self):
        what, *numbers = self.args
        if what == CHATTERING:
            return f"more than {numbers[1]} mode switches in {numbers[2]:.6g} s"
        if what == TOO_MANY_STEPS:
            return (f"more than max_steps = {numbers[1]:.0f} internal steps in a step of {numbers[2]:.6g} s (at "
                    f"t+{numbers[0]:.6g} s): take shorter communication steps, or raise the parameter max_steps")
        return f"{what} at t+{numbers[0]:.6g} s" if numbers else str(what)


NON_FINITE, UNDERFLOW, CHATTERING, TOO_MANY_STEPS = ("non-finite state", "step size underflow", "chattering",
                                                      "too many steps")


# The same tableau unrolled, for the stage loop of :func:`_attempt`.
(_, (_A21,), (_A31, _A32), (_A41, _A42, _A43), (_A51, _A52, _A53, _A54), (_A61, _A62, _A63, _A64, _A65),
 (_B1, _B2, _B3, _B4, _B5, _B6)) = _A
_E1, _E2, _E3, _E4, _E5, _E6, _E7 = _E


def _attempt(f, P, aux, x, k1, h, rtol, atol, z, x_new):
    """One DOPRI5 step of length ``h`` from ``x`` (``k1 = f(P, x, aux)``) into ``x_new``: ``(stages, scaled error)``.

    The tableau is unrolled: each stage's argument is ``x + h sum_j a_ij k_j``, summed term by term
    in the order of the tableau row (zero entries included), so the arithmetic is that of the
    generic ``x + h sum c k`` to the last bit. The six stage arguments are written into the scratch
    ``z``, which ``f`` must not keep. ``stages`` is ``(k1, ..., k7)``, ``k7 = f(P, x_new, aux)``.
    """
    n = range(len(x))
    if len(x) == 0:
        raise ValueError("max() arg is an empty sequence")  # as the generic form for an empty state
    a = h * _A21
    for i in n:
        z[i] = x[i] + a * k1[i]
    k2 = f(P, z, aux)
    a1, a2 = h * _A31, h * _A32
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i]
    k3 = f(P, z, aux)
    a1, a2, a3 = h * _A41, h * _A42, h * _A43
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i]
    k4 = f(P, z, aux)
    a1, a2, a3, a4 = h * _A51, h * _A52, h * _A53, h * _A54
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i] + a4 * k4[i]
    k5 = f(P, z, aux)
    a1, a2, a3, a4, a5 = h * _A61, h * _A62, h * _A63, h * _A64, h * _A65
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i] + a4 * k4[i] + a5 * k5[i]
    k6 = f(P, z, aux)
    b1, b2, b3, b4, b5, b6 = h * _B1, h * _B2, h * _B3, h * _B4, h * _B5, h * _B6
    for i in n:
        x_new[i] = x[i] + b1 * k1[i] + b2 * k2[i] + b3 * k3[i] + b4 * k4[i] + b5 * k5[i] + b6 * k6[i]
    k7 = f(P, x_new, aux)
    # the scaled error max_i |e_i| / (atol + rtol max(|x_i|, |x_new_i|)), as the builtin max takes it
    # (e_i without a leading 0.0 + : that changes at most the sign of a zero, which abs drops)
    e1, e2, e3, e4, e5, e6, e7 = h * _E1, h * _E2, h * _E3, h * _E4, h * _E5, h * _E6, h * _E7
    err = 0.0
    for i in n:
        e = e1 * k1[i] + e2 * k2[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] + e7 * k7[i]
        before, after = abs(x[i]), abs(x_new[i])
        scaled = abs(e) / (atol + rtol * (after if after > before else before))
        if i == 0 or scaled > err:
            err = scaled
    return (k1, k2, k3, k4, k5, k6, k7), err


def _growth(err):
    """The factor of the next step size after a step of scaled error ``err`` (kept within [0.2, 5])."""
    return 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))


def dopri5_integrate(f, P, aux, x, duration, rtol, atol, h_start, z, x_new, max_step=math.inf, max_steps=math.inf):
    """Integrate ``dx/dt = f(P, x, aux)`` over ``duration`` with error-controlled DOPRI5.

    Parameters
    ----------
    f : callable
        Right-hand side ``f(P, x, aux)``, a tuple; it must not keep ``x``, a scratch buffer that
        the next stage overwrites.
    P, aux : object
        Passed to ``f`` as they are.
    x : sequence of float
        State at the start; overwritten.
    duration : float
        Length of the interval [s]; the last step lands exactly on its end.
    rtol, atol : float
        Local error tolerances, per component: ``atol + rtol * |x_i|``.
    h_start : float
        First trial step [s]; pass the step returned by the previous call.
    z, x_new : sequence of float
        Buffers of the length of ``x``; overwritten.
    max_step : float
        Upper bound on the internal step [s].
    max_steps : float
        Upper bound on the internal steps, taken or rejected, of this call.

    Returns
    -------
    x : sequence of float
        State at the end of the interval: one of the buffers ``x`` and ``x_new``.
    h_next : float
        Step proposal for the next call.
    spare : sequence of float
        The other buffer.

    Raises
    ------
    IntegrationError
        A non-finite state, a step size underflow, or more than ``max_steps`` steps.
    """
    t, steps = 0.0, 0
    h_prop = min(h_start, max_step)
    k1 = f(P, x, aux)
    while duration - t > 1e-15 * max(1.0, duration):
        steps += 1
        if steps > max_steps:
            raise IntegrationError(TOO_MANY_STEPS, t, max_steps, duration)
        remaining = duration - t
        h = min(h_prop, remaining)
        ks, err = _attempt(f, P, aux, x, k1, h, rtol, atol, z, x_new)
        if not math.isfinite(err):
            raise IntegrationError(NON_FINITE, t)
        factor = _growth(err)
        if err <= 1.0:
            t = duration if h == remaining else t + h
            x, x_new, k1 = x_new, x, ks[6]
            if h == h_prop:  # a step cut short by the interval end says nothing new
                h_prop = min(h * factor, max_step)
        else:
            h_prop = h * factor
        if h_prop < 1e-14 * max(1.0, duration):
            raise IntegrationError(UNDERFLOW, t)
    return x, h_prop, x_new


def _dense_coefficients(x, x_new, ks, h, dense):
    """The continuous extension of an accepted DOPRI5 step into ``dense = (diff, r3, r4, r5, point)`` (order 4).

    ``x(t + theta h)`` is then :func:`_dense_at`. The sums are those of the generic ``x + h sum c k``,
    term by term, zero coefficients included.
    """
    diff, r3, r4, r5 = dense[0], dense[1], dense[2], dense[3]
    k1, k2, k3, k4, k5, k6, k7 = ks
    d1, d2, d3, d4, d5, d6, d7 = h * _D[0], h * _D[1], h * _D[2], h * _D[3], h * _D[4], h * _D[5], h * _D[6]
    for i in range(len(x)):
        diff[i] = x_new[i] - x[i]
        r3[i] = -diff[i] + h * k1[i]
        r4[i] = diff[i] - r3[i] - h * k7[i]
        r5[i] = 0.0 + d1 * k1[i] + d2 * k2[i] + d3 * k3[i] + d4 * k4[i] + d5 * k5[i] + d6 * k6[i] + d7 * k7[i]


def _dense_at(x, x_new, dense, theta, out):
    """``x(t + theta h)`` on the continuous extension of :func:`_dense_coefficients`, into ``out``.

    Returns
    -------
    sequence of float
        ``out``; at ``theta = 1`` the step's end ``x_new`` itself (copied unless ``out`` is it).
    """
    if theta == 1.0:
        if out is not x_new:
            for i in range(len(x)):
                out[i] = x_new[i]
        return out
    diff, r3, r4, r5 = dense[0], dense[1], dense[2], dense[3]
    s = 1.0 - theta
    for i in range(len(x)):
        out[i] = x[i] + theta * (diff[i] + s * (r3[i] + theta * (r4[i] + s * r5[i])))
    return out


def bracketed_root(g, gargs, a, ga, b, gb, tol):
    """Shrink a bracket ``[a, b]`` of a sign change of ``g(s, *gargs)`` (``g(a) >= 0 > g(b)``) to a width ``<= tol``.

    Illinois regula falsi (the retained end's value is halved when the same end is kept twice), with a
    bisection whenever a step fails to halve the bracket, so that it converges superlinearly on a simple
    root and never more slowly than bisection otherwise.

    Parameters
    ----------
    g : callable
        The event function ``g(s, *gargs)``, float to float; continuous on ``[a, b]``.
    gargs : tuple
        Its other arguments.
    a, b : float
        The bracket, ``a < b``.
    ga, gb : float
        ``g(a) >= 0`` and ``g(b) < 0``.
    tol : float
        The width to reach, > 0.

    Returns
    -------
    float
        The end ``b`` of the final bracket: ``g(b) < 0``, and the first sign change lies in ``(b - tol, b]``
        if ``g`` has one sign change in the bracket.
    """
    kept, bisect = 0, False
    while b - a > tol:
        width = b - a
        c = 0.5 * (a + b) if bisect else b - gb * width / (gb - ga)
        if not a < c < b:  # rounding, or g(a) = 0
            c = 0.5 * (a + b)
        gc = g(c, *gargs)
        if gc < 0.0:
            b, gb = c, gc
            if kept == 1:  # a kept twice: halve its value (Illinois)
                ga *= 0.5
            kept = 1
        else:
            a, ga = c, gc
            if kept == -1:
                gb *= 0.5
            kept = -1
        bisect = b - a > 0.5 * width
    return b


def _event_on_step(theta, events, P, aux, j, x, x_new, dense):
    """Event function ``j`` at ``x(t + theta h)`` on a step's continuous extension (its point in ``dense[4]``)."""
    return events(P, _dense_at(x, x_new, dense, theta, dense[4]), aux)[j]


def dopri5_hybrid(f, events, switch, P, aux, x, duration, tol, h_start, z, x_new, dense, max_switches=1000):
    """Integrate a system whose right-hand side changes at events: ``dx/dt = f(P, x, aux)``, error-controlled DOPRI5.

    The mode lives in ``aux`` (which ``switch`` changes in place). It holds while every event
    function is >= 0. After each accepted step the event functions are evaluated at its end; where
    one is < 0, the first sign change inside the step is located on the step's continuous
    extension (:func:`_dense_at`, order 4) with :func:`bracketed_root`, the step is cut there, at
    the end of the final bracket (where the event function is already < 0, so that the new mode is
    consistent), ``switch`` gives the new mode and state, and the integration goes on from that
    point. Two sign changes of one event function within one internal step are not seen; the error
    control keeps internal steps short against the dynamics.

    Parameters
    ----------
    f : callable
        ``f(P, x, aux)``: the right-hand side in the mode ``aux`` holds, a tuple; it must not keep
        ``x``, a scratch buffer that the next stage overwrites.
    events : callable
        ``events(P, x, aux)``: the event functions, a tuple of floats; >= 0 at the start.
    switch : callable
        ``switch(P, x, aux, g)``: the new mode (in ``aux``) and state (in ``x``) after the events
        ``j`` with ``g[j] < 0``.
    P, aux : object
        Passed to the three as they are.
    x : sequence of float
        State at the start; overwritten.
    duration : float
        Length of the interval [s]; the last step lands exactly on its end.
    tol : Tolerances
        ``rtol``, ``atol`` and ``max_steps`` as in :func:`dopri5_integrate`, and ``event_tol`` [s]: an
        event is placed at most this much after the sign change on the continuous extension.
    h_start : float
        First trial step [s]; pass the step returned by the previous call.
    z, x_new : sequence of float
        Buffers of the length of ``x``; overwritten.
    dense : tuple
        Five such buffers, for the continuous extension.
    max_switches : int
        More switches than this within one call raise IntegrationError (chattering).

    Returns
    -------
    x : sequence of float
        State at the end of the interval: one of the buffers ``x`` and ``x_new``.
    h_next : float
        Step proposal for the next call.
    spare : sequence of float
        The other buffer.

    Raises
    ------
    IntegrationError
        A non-finite state, a step size underflow, too many steps or too many switches.
    """
    t, h_prop, switches, steps = 0.0, h_start, 0, 0
    k1, g = f(P, x, aux), events(P, x, aux)
    while duration - t > 1e-15 * max(1.0, duration):
        steps += 1
        if steps > tol.max_steps:
            raise IntegrationError(TOO_MANY_STEPS, t, tol.max_steps, duration)
        remaining = duration - t
        h = min(h_prop, remaining)
        ks, err = _attempt(f, P, aux, x, k1, h, tol.rtol, tol.atol, z, x_new)
        if not math.isfinite(err):
            raise IntegrationError(NON_FINITE, t)
        factor = _growth(err)
        if err <= 1.0:
            g_new = events(P, x_new, aux)
            if _any_below_zero(g_new):
                _dense_coefficients(x, x_new, ks, h, dense)
                theta = _first_event(events, P, aux, x, x_new, dense, g, g_new, tol.event_tol / h)
                _dense_at(x, x_new, dense, theta, x_new)
                switch(P, x_new, aux, events(P, x_new, aux))
                k1, g = f(P, x_new, aux), events(P, x_new, aux)
                switches += 1
                if switches > max_switches:
                    raise IntegrationError(CHATTERING, t, max_switches, duration)
            else:
                theta, k1, g = 1.0, ks[6], g_new
            t = duration if h == remaining and theta == 1.0 else t + theta * h
            x, x_new = x_new, x
            if h == h_prop:  # a step cut short by the interval end says nothing new
                h_prop = h * factor
        else:
            h_prop = h * factor
        if h_prop < 1e-14 * max(1.0, duration):
            raise IntegrationError(UNDERFLOW, t)
    return x, h_prop, x_new


def _any_below_zero(g):
    for value in g:
        if value < 0.0:
            return True
    return False


def _first_event(events, P, aux, x, x_new, dense, g_old, g_new, tol):
    """``theta`` of the first event in a step: the earliest bracket end over the event functions < 0 at its end."""
    theta = 1.0
    for j in range(len(g_new)):
        if not g_new[j] < 0.0:
            continue
        gb = g_new[j] if theta == 1.0 else _event_on_step(theta, events, P, aux, j, x, x_new, dense)
        if gb < 0.0 and tol < theta:
            theta = bracketed_root(_event_on_step, (events, P, aux, j, x, x_new, dense), 0.0, g_old[j], theta, gb,
                                   tol)
    return theta
