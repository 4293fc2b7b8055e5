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

from ..parameters import describe, param, require, store_pairs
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

    alpha_l1: float = param(0.6, "A", "Link 1 saturation level alpha_l (>= 0)", minimum=0.0)
    alpha_l2: float = param(0.3, "A", "Link 2 saturation level alpha_l (>= 0)", minimum=0.0)
    alpha_m1: float = param(0.25, "A", "Motor 1 saturation level alpha_m (>= 0)", minimum=0.0)
    alpha_m2: float = param(0.6, "A", "Motor 2 saturation level alpha_m (>= 0)", minimum=0.0)
    beta_l1: float = param(3.0, "1/rad", "Link 1 slope beta_l", minimum=0.0)
    beta_l2: float = param(1.0, "1/rad", "Link 2 slope beta_l", minimum=0.0)
    R_cl1: float = param(25.0, "rad/(A.s)", "Link 1 damping-injection rate R_cl", minimum=0.0)
    R_cl2: float = param(40.0, "rad/(A.s)", "Link 2 damping-injection rate R_cl", minimum=0.0)
    R_cm1: float = param(0.25, "rad/(A.s)", "Motor 1 damping-injection rate R_cm", minimum=0.0)
    R_cm2: float = param(0.25, "rad/(A.s)", "Motor 2 damping-injection rate R_cm", minimum=0.0)
    K_c1: float = param(0.1, "A/rad", "Spring K_c on x_cm1", minimum=0.0)
    K_c2: float = param(0.1, "A/rad", "Spring K_c on x_cm2", minimum=0.0)
    alpha_s1: float = param(0.35, "A", "Sigma 1 saturation level alpha_sigma", minimum=0.0)
    alpha_s2: float = param(0.3, "A", "Sigma 2 saturation level alpha_sigma", minimum=0.0)
    beta_s1: float = param(2.5, "1", "Sigma 1 slope beta_sigma", minimum=0.0)
    beta_s2: float = param(3.0, "1", "Sigma 2 slope beta_sigma", minimum=0.0)
    K_sigma1: float = param(1.0, "1/s", "Leak rate K_sigma of sigma1", minimum=0.0)
    K_sigma2: float = param(1.0, "1/s", "Leak rate K_sigma of sigma2", minimum=0.0)

    def __post_init__(self):
        super().__post_init__()
        require(self, ("alpha_s1", "alpha_s2", "beta_s1", "beta_s2", "K_sigma1", "K_sigma2"))
        store_pairs(self, SIGMA_PAIRS)  # beside Prop. 2's (sat_pbc.PAIRS), stored by super().__post_init__()


#: The per-joint parameters of the sigma terms, each stored as a pair ``P.<stem> = (<stem>1, <stem>2)``.
SIGMA_PAIRS = ("alpha_s", "beta_s", "K_sigma")


PARAMETERS = describe(Parameters)


def _sigma_gradients(P, x_c):
    """``grad Phi_sigma(sigma)``, a pair [A]."""
    (a1, a2), (b1, b2) = P.alpha_s, P.beta_s
    return saturation.gradient(a1, b1, x_c[4]), saturation.gradient(a2, b2, x_c[5])


def bounds(P):
    """Saturation bounds alpha_l_i + alpha_m_i + alpha_s_i of |u_i| [A]."""
    b1, b2 = sat_pbc.bounds(P)
    return b1 + P.alpha_s[0], b2 + P.alpha_s[1]


def control(P, x_c, y):
    """Eq. ``uxi``: the motor command ``(u_1, u_2)`` [A]."""
    (g_l1, g_l2), (g_m1, g_m2) = sat_pbc.gradients(P, x_c, y)
    g_s1, g_s2 = _sigma_gradients(P, x_c)
    b1, b2 = bounds(P)
    return saturation.bounded(-g_l1 - g_m1 - g_s1, b1), saturation.bounded(-g_l2 - g_m2 - g_s2, b2)


def equilibrium_states(P):
    """x_c at q = q_*: x_cl = x_cm = 0 as in Prop. 2, and dsigma/dt = -K_sigma sigma = 0 needs sigma = 0."""
    return [0.0] * len(STATES)


def state_derivative(P, x_c, y):
    """``d(x_cl, x_cm, sigma)/dt``: eq. ``xc`` and the sigma dynamics of Prop. 3."""
    (a1, a2), (b1, b2), (r1, r2), (k1, k2) = P.alpha_s, P.beta_s, P.q_ref, P.K_sigma
    s1, s2 = x_c[4], x_c[5]
    d_sigma = (
        saturation.hessian(a1, b1, s1) * (y[2] - r1) - k1 * s1,
        saturation.hessian(a2, b2, s2) * (y[3] - r2) - k2 * s2,
    )
    return sat_pbc.state_derivative(P, x_c, y) + d_sigma


def storage(P, x_c, y):
    """H_c = Phi_l + Phi_m + 1/2 ||x_cm||^2_{K_c} + Phi_sigma(sigma) (not a Lyapunov function)."""
    (a1, a2), (b1, b2) = P.alpha_s, P.beta_s
    return sat_pbc.storage(P, x_c, y) + (saturation.potential(a1, b1, x_c[4]) + saturation.potential(a2, b2, x_c[5]))


gain_conditions = sat_pbc.gain_conditions
