"""Prop. 2 with the integral-like state sigma of Prop. 3.

    dsigma/dt = Hess Phi_sigma(sigma) (q_m - q_*) - K_sigma sigma
    u         = -grad Phi_l(z_l) - grad Phi_m(z_m) - grad Phi_sigma(sigma)   (eq. uxi)

with Phi_sigma of eq. ``Phis``, so |u_i| <= alpha_l_i + alpha_m_i + alpha_s_i.
x_cl and x_cm evolve as in Prop. 2.

========  ===================================  =====
symbol    meaning                              unit
========  ===================================  =====
sigma     integral-like state                  (none: the paper's sigma
                                               dynamics fix no unit)
alpha_s   saturation level of the sigma term   A
beta_s    slope of the sigma term              1/(unit of sigma)
K_sigma   leak rate of sigma                   1/s
========  ===================================  =====

H_c: the closed loop is no longer port-Hamiltonian, and the paper gives no
storage function for it. This module reports the Prop. 2 part plus the
potential of the sigma term, H_c = Phi_l + Phi_m + 1/2 ||x_cm||^2_{K_c}
+ Phi_sigma(sigma). It vanishes only at the set point, but it is not a
Lyapunov function: H + H_c may rise along solutions.

The defaults are the paper's Prop. 3 experiment: the gains under Prop. 3
and table ``cpar``.
"""
import dataclasses

from ..parameters import describe, pair, param, require
from ..signals import names, state
from . import sat_pbc, saturation

INPUT_SIGNALS = sat_pbc.INPUT_SIGNALS
STATE_SIGNALS = sat_pbc.STATE_SIGNALS + (state("sigma1", ""), state("sigma2", ""))  # sigma has no unit
INPUTS, STATES = names(INPUT_SIGNALS), names(STATE_SIGNALS)
#: Direct feedthrough as in Prop. 2: the sigma terms of :func:`control` and :func:`storage` read the state alone.
FEEDTHROUGH = sat_pbc.FEEDTHROUGH


@dataclasses.dataclass(frozen=True)
class Parameters(sat_pbc.Parameters):
    """Set point and gains of Prop. 3 (defaults: the paper's experiment)."""

    alpha_l1: float = param(0.6, "A", "Link 1 saturation level alpha_l (>= 0)")
    alpha_l2: float = param(0.3, "A", "Link 2 saturation level alpha_l (>= 0)")
    alpha_m1: float = param(0.25, "A", "Motor 1 saturation level alpha_m (>= 0)")
    alpha_m2: float = param(0.6, "A", "Motor 2 saturation level alpha_m (>= 0)")
    beta_l1: float = param(3.0, "1/rad", "Link 1 slope beta_l")
    beta_l2: float = param(1.0, "1/rad", "Link 2 slope beta_l")
    R_cl1: float = param(25.0, "rad/(A.s)", "Link 1 damping-injection rate R_cl")
    R_cl2: float = param(40.0, "rad/(A.s)", "Link 2 damping-injection rate R_cl")
    R_cm1: float = param(0.25, "rad/(A.s)", "Motor 1 damping-injection rate R_cm")
    R_cm2: float = param(0.25, "rad/(A.s)", "Motor 2 damping-injection rate R_cm")
    K_c1: float = param(0.1, "A/rad", "Spring K_c on x_cm1")
    K_c2: float = param(0.1, "A/rad", "Spring K_c on x_cm2")
    alpha_s1: float = param(0.35, "A", "Sigma 1 saturation level alpha_sigma")
    alpha_s2: float = param(0.3, "A", "Sigma 2 saturation level alpha_sigma")
    beta_s1: float = param(2.5, "1", "Sigma 1 slope beta_sigma")
    beta_s2: float = param(3.0, "1", "Sigma 2 slope beta_sigma")
    K_sigma1: float = param(1.0, "1/s", "Leak rate K_sigma of sigma1")
    K_sigma2: float = param(1.0, "1/s", "Leak rate K_sigma of sigma2")

    def __post_init__(self):
        super().__post_init__()
        require(self, ("alpha_s1", "alpha_s2", "beta_s1", "beta_s2", "K_sigma1", "K_sigma2"))


PARAMETERS = describe(Parameters)


def _sigma_terms(P, x_c):
    return pair(P, "alpha_s"), pair(P, "beta_s"), x_c[4:6]


def bounds(P):
    """Saturation bounds alpha_l_i + alpha_m_i + alpha_s_i of |u_i| [A]."""
    return tuple(b + a for b, a in zip(sat_pbc.bounds(P), pair(P, "alpha_s")))


def control(P, x_c, y):
    """Eq. ``uxi``: the motor command ``(u_1, u_2)`` [A]."""
    g_l, g_m = sat_pbc.gradients(P, x_c, y)
    g_s = tuple(map(saturation.gradient, *_sigma_terms(P, x_c)))
    return tuple(
        saturation.bounded(-gl - gm - gs, b) for gl, gm, gs, b in zip(g_l, g_m, g_s, bounds(P))
    )


def equilibrium_states(P):
    """x_c at q = q_*: x_cl = x_cm = 0 as in Prop. 2, and dsigma/dt = -K_sigma sigma = 0 needs sigma = 0."""
    return [0.0] * len(STATES)


def state_derivative(P, x_c, y):
    """``d(x_cl, x_cm, sigma)/dt``: eq. ``xc`` and the sigma dynamics of Prop. 3."""
    hess = tuple(map(saturation.hessian, *_sigma_terms(P, x_c)))
    d_sigma = [
        h * (qm - qr) - k * s
        for h, qm, qr, k, s in zip(hess, y[2:4], pair(P, "q_ref"), pair(P, "K_sigma"), x_c[4:6])
    ]
    return sat_pbc.state_derivative(P, x_c, y) + d_sigma


def storage(P, x_c, y):
    """H_c = Phi_l + Phi_m + 1/2 ||x_cm||^2_{K_c} + Phi_sigma(sigma) (not a Lyapunov function)."""
    return sat_pbc.storage(P, x_c, y) + sum(map(saturation.potential, *_sigma_terms(P, x_c)))


gain_conditions = sat_pbc.gain_conditions
