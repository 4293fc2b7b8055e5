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
    """One classical fourth-order Runge-Kutta step."""
    k1 = f(x)
    k2 = f(_axpy(x, 0.5 * h, (1.0, k1)))
    k3 = f(_axpy(x, 0.5 * h, (1.0, k2)))
    k4 = f(_axpy(x, h, (1.0, k3)))
    return _axpy(x, h / 6.0, (1.0, k1), (2.0, k2), (2.0, k3), (1.0, k4))


def rk4_integrate(f, x, duration, max_step):
    """Integrate over ``duration`` in equal RK4 sub-steps no longer than ``max_step``."""
    n = max(1, math.ceil(duration / max_step - 1e-9))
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


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Local error tolerances of :func:`dopri5_integrate`."""

    rtol: float = param(1e-10, "1", "Relative tolerance of the DOPRI5 integrator")
    atol: float = param(1e-12, "1", "Absolute tolerance of the DOPRI5 integrator")

    def __post_init__(self):
        require(self, ("rtol", "atol"))


class IntegrationError(ArithmeticError):
    """The adaptive integrator could not meet its tolerance."""


def dopri5_integrate(f, x, duration, rtol, atol, h_start, max_step=math.inf):
    """Integrate ``dx/dt = f(x)`` over ``duration`` with error-controlled DOPRI5.

    Parameters
    ----------
    f : callable
        Right-hand side, list of floats to list of floats.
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
    while duration - t > 1e-15 * max(1.0, duration):
        remaining = duration - t
        h = min(h_prop, remaining)
        ks = [k1]
        for row in _A[1:]:
            ks.append(f(_axpy(x, h, *zip(row, ks))))
        x_new = _axpy(x, h, *zip(_A[6], ks))
        e = _axpy([0.0] * len(x), h, *zip(_E, ks))
        err = max(
            abs(ei) / (atol + rtol * max(abs(xi), abs(yi)))
            for ei, xi, yi in zip(e, x, x_new)
        )
        if not math.isfinite(err):
            raise IntegrationError(f"non-finite state at t+{t:.6g} s")
        factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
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
