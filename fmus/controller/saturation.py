"""The saturated potential of eq. ``zPhi`` and its derivatives, per component.

Phi(z) = sum_i alpha_i / beta_i ln(cosh(beta_i z_i)), whose gradient
alpha_i tanh(beta_i z_i) is bounded by alpha_i and whose Hessian is
diag(alpha_i beta_i sech^2(beta_i z_i)).
"""
import math

_LN2 = math.log(2.0)


def potential(alpha, beta, z):
    """alpha / beta ln(cosh(beta z)), evaluated without overflow."""
    a = abs(beta * z)
    return alpha / beta * (a + math.log1p(math.exp(-2.0 * a)) - _LN2)


def gradient(alpha, beta, z):
    """alpha tanh(beta z)."""
    return alpha * math.tanh(beta * z)


def hessian(alpha, beta, z):
    """alpha beta sech^2(beta z)."""
    t = math.tanh(beta * z)
    return alpha * beta * (1.0 - t * t)


def bounded(u, bound):
    """Clip ``u`` to [-bound, bound]; a NaN command becomes 0 (motor off).

    Rounding cannot push a sum of bounded tanh terms past its bound by more
    than an ulp, but a NaN measurement or state would; the command the FMU
    emits must respect the bound in every situation.
    """
    if u != u:
        return 0.0
    return max(-bound, min(bound, u))
