"""Fixed-input ODE integrators in plain Python (stdlib only).

The FMUs hold their inputs constant over a communication step (zero-order
hold), so every integration here is of an autonomous right-hand side
``f(x) -> dx`` with ``x`` a list of floats.
"""
import dataclasses
import math

from .parameters import param, require


def _axpy(x, h, *terms):
    """Return ``x + h * sum(c_i * k_i)`` for ``terms = ((c_1, k_1), ...)``."""
    out = list(x)
    for c, k in terms:
        hc = h * c
        for i, ki in enumerate(k):
            out[i] += hc * ki
    return out


def euler_step(f, x, h):
    """One explicit Euler step, ``x + h f(x)``."""
    return _axpy(x, h, (1.0, f(x)))


def rk4_step(f, x, h):
    """One classical fourth-order Runge-Kutta step.

    The stages are written out; the sums are those of ``_axpy``, term by term in the same order, so
    the result is the same to the last bit.
    """
    n = range(len(x))
    half = 0.5 * h
    k1 = f(x)
    k2 = f([x[i] + half * k1[i] for i in n])
    k3 = f([x[i] + half * k2[i] for i in n])
    k4 = f([x[i] + h * k3[i] for i in n])
    w1 = h / 6.0
    w2 = w1 * 2.0
    return [x[i] + w1 * k1[i] + w2 * k2[i] + w2 * k3[i] + w1 * k4[i] for i in n]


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


def rk4_integrate(f, x, duration, max_step):
    """Integrate over ``duration`` in :func:`rk4_substeps` equal RK4 sub-steps no longer than ``max_step``."""
    n = rk4_substeps(duration, max_step)
    h = duration / n
    for _ in range(n):
        x = rk4_step(f, x, h)
    return x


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

    def __post_init__(self):
        require(self, ("rtol", "atol", "event_tol"))


class IntegrationError(ArithmeticError):
    """The adaptive integrator could not meet its tolerance."""


# The same tableau unrolled, for the stage loop of :func:`_attempt`.
(_, (_A21,), (_A31, _A32), (_A41, _A42, _A43), (_A51, _A52, _A53, _A54), (_A61, _A62, _A63, _A64, _A65),
 (_B1, _B2, _B3, _B4, _B5, _B6)) = _A
_E1, _E2, _E3, _E4, _E5, _E6, _E7 = _E


def _attempt(f, x, k1, h, rtol, atol, z=None):
    """One DOPRI5 step of length ``h`` from ``x`` (``k1 = f(x)``): ``(x_new, stages, scaled error)``.

    The tableau is unrolled: each stage's argument is ``x + h sum_j a_ij k_j``, summed term by term
    in the order of the tableau row (zero entries included), so the arithmetic is that of the
    generic ``_axpy`` to the last bit. The six stage arguments are written into the scratch list
    ``z`` (``len(x)`` floats; one is made if none is given), which ``f`` must not keep; ``x_new`` is
    a new list. ``stages`` is the tuple ``(k1, ..., k7)``, ``k7 = f(x_new)``.
    """
    n = range(len(x))
    if z is None:
        z = [0.0] * len(x)
    a = h * _A21
    for i in n:
        z[i] = x[i] + a * k1[i]
    k2 = f(z)
    a1, a2 = h * _A31, h * _A32
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i]
    k3 = f(z)
    a1, a2, a3 = h * _A41, h * _A42, h * _A43
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i]
    k4 = f(z)
    a1, a2, a3, a4 = h * _A51, h * _A52, h * _A53, h * _A54
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i] + a4 * k4[i]
    k5 = f(z)
    a1, a2, a3, a4, a5 = h * _A61, h * _A62, h * _A63, h * _A64, h * _A65
    for i in n:
        z[i] = x[i] + a1 * k1[i] + a2 * k2[i] + a3 * k3[i] + a4 * k4[i] + a5 * k5[i]
    k6 = f(z)
    b1, b2, b3, b4, b5, b6 = h * _B1, h * _B2, h * _B3, h * _B4, h * _B5, h * _B6
    x_new = [x[i] + b1 * k1[i] + b2 * k2[i] + b3 * k3[i] + b4 * k4[i] + b5 * k5[i] + b6 * k6[i] for i in n]
    k7 = f(x_new)
    # the scaled error max_i |e_i| / (atol + rtol max(|x_i|, |x_new_i|)), as the builtin max takes it
    # (e_i without _axpy's leading 0.0 + : that changes at most the sign of a zero, which abs drops)
    e1, e2, e3, e4, e5, e6, e7 = h * _E1, h * _E2, h * _E3, h * _E4, h * _E5, h * _E6, h * _E7
    err = None
    for i in n:
        e = e1 * k1[i] + e2 * k2[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] + e7 * k7[i]
        before, after = abs(x[i]), abs(x_new[i])
        scaled = abs(e) / (atol + rtol * (after if after > before else before))
        if err is None or scaled > err:
            err = scaled
    if err is None:
        raise ValueError("max() arg is an empty sequence")  # as the generic form for an empty state
    return x_new, (k1, k2, k3, k4, k5, k6, k7), err


def _growth(err):
    """The factor of the next step size after a step of scaled error ``err`` (kept within [0.2, 5])."""
    return 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))


def dopri5_integrate(f, x, duration, rtol, atol, h_start, max_step=math.inf):
    """Integrate ``dx/dt = f(x)`` over ``duration`` with error-controlled DOPRI5.

    Parameters
    ----------
    f : callable
        Right-hand side, list of floats to list of floats (a new list); it must not keep its
        argument, a scratch list that the next stage overwrites.
    x : list of float
        State at the start.
    duration : float
        Length of the interval [s]; the last step lands exactly on its end.
    rtol, atol : float
        Local error tolerances, per component: ``atol + rtol * |x_i|``.
    h_start : float
        First trial step [s]; pass the step returned by the previous call.
    max_step : float
        Upper bound on the internal step [s].

    Returns
    -------
    x : list of float
        State at the end of the interval.
    h_next : float
        Step proposal for the next call.
    """
    t = 0.0
    h_prop = min(h_start, max_step)
    k1 = f(x)
    scratch = [0.0] * len(x)  # the stages' arguments, reused by every attempt
    while duration - t > 1e-15 * max(1.0, duration):
        remaining = duration - t
        h = min(h_prop, remaining)
        x_new, ks, err = _attempt(f, x, k1, h, rtol, atol, scratch)
        if not math.isfinite(err):
            raise IntegrationError(f"non-finite state at t+{t:.6g} s")
        factor = _growth(err)
        if err <= 1.0:
            t = duration if h == remaining else t + h
            x, k1 = x_new, ks[6]
            if h == h_prop:  # a step cut short by the interval end says nothing new
                h_prop = min(h * factor, max_step)
        else:
            h_prop = h * factor
        if h_prop < 1e-14 * max(1.0, duration):
            raise IntegrationError(f"step size underflow at t+{t:.6g} s")
    return x, h_prop


def _dense_output(x, x_new, ks, h):
    """The continuous extension of an accepted DOPRI5 step: ``theta -> x(t + theta h)``, order 4."""
    diff = [b - a for a, b in zip(x, x_new)]
    r3 = _axpy([-d for d in diff], h, (1.0, ks[0]))
    r4 = [d - r - h * k for d, r, k in zip(diff, r3, ks[6])]
    r5 = _axpy([0.0] * len(x), h, *zip(_D, ks))

    def at(theta):
        if theta == 1.0:
            return list(x_new)
        s = 1.0 - theta
        return [a + theta * (d + s * (c3 + theta * (c4 + s * c5)))
                for a, d, c3, c4, c5 in zip(x, diff, r3, r4, r5)]

    return at


def bracketed_root(g, a, ga, b, gb, tol):
    """Shrink a bracket ``[a, b]`` of a sign change of ``g`` (``g(a) >= 0 > g(b)``) to a width ``<= tol``.

    Illinois regula falsi (the retained end's value is halved when the same end is kept twice), with a
    bisection whenever a step fails to halve the bracket, so that it converges superlinearly on a simple
    root and never more slowly than bisection otherwise.

    Parameters
    ----------
    g : callable
        The event function, float to float; continuous on ``[a, b]``.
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
        gc = g(c)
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


def dopri5_hybrid(f, events, switch, x, mode, duration, tol, h_start, max_switches=1000):
    """Integrate a system whose right-hand side changes at events: ``dx/dt = f(mode, x)``, error-controlled DOPRI5.

    The mode holds while every event function is >= 0. After each accepted step the event functions
    are evaluated at its end; where one is < 0, the first sign change inside the step is located on
    the step's continuous extension (:func:`_dense_output`, order 4) with :func:`bracketed_root`, the
    step is cut there, at the end of the final bracket (where the event function is already < 0, so
    that the new mode is consistent), ``switch`` gives the new mode and state, and the integration
    goes on from that point. Two sign changes of one event function within one internal step are
    not seen; the error control keeps internal steps short against the dynamics.

    Parameters
    ----------
    f : callable
        ``f(mode, x)``: the right-hand side in ``mode``, list of floats to list of floats (a new list);
        it must not keep ``x``, a scratch list that the next stage overwrites.
    events : callable
        ``events(mode, x)``: the event functions, a sequence of floats; >= 0 at the start.
    switch : callable
        ``switch(mode, x, hit)``: the new ``(mode, x)`` after the events of index in ``hit`` (those < 0).
    x : list of float
        State at the start.
    mode : object
        Mode at the start.
    duration : float
        Length of the interval [s]; the last step lands exactly on its end.
    tol : Tolerances
        ``rtol``, ``atol`` as in :func:`dopri5_integrate`, and ``event_tol`` [s]: an event is placed
        at most this much after the sign change on the continuous extension.
    h_start : float
        First trial step [s]; pass the step returned by the previous call.
    max_switches : int
        More switches than this within one call raise IntegrationError (chattering).

    Returns
    -------
    x : list of float
        State at the end of the interval.
    h_next : float
        Step proposal for the next call.
    mode : object
        Mode at the end of the interval.

    Raises
    ------
    IntegrationError
        A non-finite state, a step size underflow, or too many switches.
    """
    t, h_prop, switches = 0.0, h_start, 0
    k1, g = f(mode, x), events(mode, x)
    scratch = [0.0] * len(x)  # the stages' arguments, reused by every attempt
    while duration - t > 1e-15 * max(1.0, duration):
        remaining = duration - t
        h = min(h_prop, remaining)
        x_new, ks, err = _attempt(lambda z: f(mode, z), x, k1, h, tol.rtol, tol.atol, scratch)
        if not math.isfinite(err):
            raise IntegrationError(f"non-finite state at t+{t:.6g} s")
        factor = _growth(err)
        if err <= 1.0:
            g_new = events(mode, x_new)
            hit = [j for j, gj in enumerate(g_new) if gj < 0.0]
            if hit:
                theta, x_new = _first_event(events, mode, _dense_output(x, x_new, ks, h), hit, g, g_new,
                                            tol.event_tol / h)
                g_new = events(mode, x_new)
                mode, x_new = switch(mode, x_new, [j for j, gj in enumerate(g_new) if gj < 0.0])
                k1, g = f(mode, x_new), events(mode, x_new)
                switches += 1
                if switches > max_switches:
                    raise IntegrationError(f"more than {max_switches} mode switches in {duration:.6g} s")
            else:
                theta, k1, g = 1.0, ks[6], g_new
            t = duration if h == remaining and theta == 1.0 else t + theta * h
            x = x_new
            if h == h_prop:  # a step cut short by the interval end says nothing new
                h_prop = h * factor
        else:
            h_prop = h * factor
        if h_prop < 1e-14 * max(1.0, duration):
            raise IntegrationError(f"step size underflow at t+{t:.6g} s")
    return x, h_prop, mode


def _first_event(events, mode, dense, hit, g_old, g_new, tol):
    """``(theta, x)`` at the first event in a step: the earliest bracket end over the event functions ``hit``."""
    theta = 1.0
    for j in hit:
        gb = g_new[j] if theta == 1.0 else events(mode, dense(theta))[j]
        if gb < 0.0 and tol < theta:
            theta = bracketed_root(lambda s: events(mode, dense(s))[j], 0.0, g_old[j], theta, gb, tol)
    return theta, dense(theta)
