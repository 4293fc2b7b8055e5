"""The saturated, position-only PBC of Prop. 2.

With z_l = q_l - q_* + x_cl and z_m = q_m - q_* + x_cm (eq. ``zPhi``):

    u        = -grad Phi_l(z_l) - grad Phi_m(z_m)                 (eq. uzeta)
    dx_cl/dt = -R_cl grad Phi_l(z_l)                              (eq. xc)
    dx_cm/dt = -R_cm (grad Phi_m(z_m) + K_c x_cm)

so |u_i| <= alpha_l_i + alpha_m_i. The closed loop is port-Hamiltonian with
H_zeta = H + Phi_l + Phi_m + 1/2 ||x_cm||^2_{K_c} (eq. ``Hzeta``); the
controller's part of it is H_c = Phi_l + Phi_m + 1/2 ||x_cm||^2_{K_c}.

=======  ====================================  ==========
symbol   meaning                               unit
=======  ====================================  ==========
x_cl     virtual link state                    rad
x_cm     virtual motor state                   rad
alpha_l  link saturation level                 A
alpha_m  motor saturation level                A
beta_l   link slope                            1/rad
beta_m   motor slope                           1/rad
R_cl     link damping-injection rate           rad/(A.s)
R_cm     motor damping-injection rate          rad/(A.s)
K_c      spring on x_cm                        A/rad
=======  ====================================  ==========

The defaults are the gains of eq. ``gains`` with case C1 of table ``acase``.
"""
import dataclasses

from ..parameters import describe, param, require, require_finite, store_pairs
from ..signals import ANGLES, measured, names, state
from . import saturation

INPUT_SIGNALS = measured(ANGLES)
STATE_SIGNALS = tuple(state(name, "rad") for name in ("x_cl1", "x_cl2", "x_cm1", "x_cm2"))
INPUTS, STATES = names(INPUT_SIGNALS), names(STATE_SIGNALS)
#: Direct feedthrough of :func:`control` and :func:`storage`: the inputs each output depends on at the same
#: instant. u_i reads joint i's angles (through z_l_i and z_m_i), H_c all four.
FEEDTHROUGH = {"i_m1": ("q_l1", "q_m1"), "i_m2": ("q_l2", "q_m2"), "H_c": INPUTS}

#: Table ``acase``: (alpha_l_i, alpha_m_i) for both joints.
CASES = {"C1": (0.8, 0.4), "C2": (0.2, 1.0), "C3": (0.0, 1.2)}


@dataclasses.dataclass(frozen=True)
class Parameters:
    """Set point and gains of Prop. 2."""

    q_ref1: float = param(-1.0, "rad", "Set point q_* of link 1", robot_angle="set point")
    q_ref2: float = param(1.0, "rad", "Set point q_* of link 2", robot_angle="set point")
    alpha_l1: float = param(0.8, "A", "Link 1 saturation level alpha_l (>= 0)", minimum=0.0)
    alpha_l2: float = param(0.8, "A", "Link 2 saturation level alpha_l (>= 0)", minimum=0.0)
    alpha_m1: float = param(0.4, "A", "Motor 1 saturation level alpha_m (>= 0)", minimum=0.0)
    alpha_m2: float = param(0.4, "A", "Motor 2 saturation level alpha_m (>= 0)", minimum=0.0)
    beta_l1: float = param(2.0, "1/rad", "Link 1 slope beta_l", minimum=0.0)
    beta_l2: float = param(1.0, "1/rad", "Link 2 slope beta_l", minimum=0.0)
    beta_m1: float = param(1.0, "1/rad", "Motor 1 slope beta_m", minimum=0.0)
    beta_m2: float = param(1.0, "1/rad", "Motor 2 slope beta_m", minimum=0.0)
    R_cl1: float = param(10.0, "rad/(A.s)", "Link 1 damping-injection rate R_cl", minimum=0.0)
    R_cl2: float = param(40.0, "rad/(A.s)", "Link 2 damping-injection rate R_cl", minimum=0.0)
    R_cm1: float = param(25.0, "rad/(A.s)", "Motor 1 damping-injection rate R_cm", minimum=0.0)
    R_cm2: float = param(25.0, "rad/(A.s)", "Motor 2 damping-injection rate R_cm", minimum=0.0)
    K_c1: float = param(5.0, "A/rad", "Spring K_c on x_cm1", minimum=0.0)
    K_c2: float = param(5.0, "A/rad", "Spring K_c on x_cm2", minimum=0.0)

    def __post_init__(self):
        require_finite(self, ("q_ref1", "q_ref2"))
        require(self, ("alpha_l1", "alpha_l2", "alpha_m1", "alpha_m2"), positive=False)
        require(self, ("beta_l1", "beta_l2", "beta_m1", "beta_m2"))
        require(self, ("R_cl1", "R_cl2", "R_cm1", "R_cm2", "K_c1", "K_c2"))
        store_pairs(self, PAIRS)  # P.q_ref = (q_ref1, q_ref2), ...: what the equations read


#: The per-joint parameters, each stored as a pair ``P.<stem> = (<stem>1, <stem>2)``.
PAIRS = ("q_ref", "alpha_l", "alpha_m", "beta_l", "beta_m", "R_cl", "R_cm", "K_c")


PARAMETERS = describe(Parameters)


def case_parameters(case, **overrides):
    """Parameters of eq. ``gains`` with the alphas of case ``C1``, ``C2`` or ``C3``."""
    alpha_l, alpha_m = CASES[case]
    values = dict(alpha_l1=alpha_l, alpha_l2=alpha_l, alpha_m1=alpha_m, alpha_m2=alpha_m)
    values.update(overrides)
    return Parameters(**values)


def equilibrium_states(P):
    """x_c at the closed-loop equilibrium q = q_*: z_l = z_m = 0 needs x_cl = x_cm = 0."""
    return [0.0] * len(STATES)


def errors(P, x_c, y):
    """``(z_l, z_m)``, each a pair: the arguments of Phi_l and Phi_m."""
    r1, r2 = P.q_ref
    z_l = (y[0] - r1 + x_c[0], y[1] - r2 + x_c[1])
    z_m = (y[2] - r1 + x_c[2], y[3] - r2 + x_c[3])
    return z_l, z_m


def gradients(P, x_c, y):
    """``(grad Phi_l(z_l), grad Phi_m(z_m))``, each a pair [A]."""
    (z_l1, z_l2), (z_m1, z_m2) = errors(P, x_c, y)
    (a_l1, a_l2), (b_l1, b_l2) = P.alpha_l, P.beta_l
    (a_m1, a_m2), (b_m1, b_m2) = P.alpha_m, P.beta_m
    g_l = (saturation.gradient(a_l1, b_l1, z_l1), saturation.gradient(a_l2, b_l2, z_l2))
    g_m = (saturation.gradient(a_m1, b_m1, z_m1), saturation.gradient(a_m2, b_m2, z_m2))
    return g_l, g_m


def bounds(P):
    """Saturation bounds alpha_l_i + alpha_m_i of |u_i| [A]."""
    return P.alpha_l[0] + P.alpha_m[0], P.alpha_l[1] + P.alpha_m[1]


def control(P, x_c, y):
    """Eq. ``uzeta``: the motor command ``(u_1, u_2)`` [A]."""
    (g_l1, g_l2), (g_m1, g_m2) = gradients(P, x_c, y)
    b1, b2 = bounds(P)
    return saturation.bounded(-g_l1 - g_m1, b1), saturation.bounded(-g_l2 - g_m2, b2)


def state_derivative(P, x_c, y):
    """Eq. ``xc``: ``d(x_cl, x_cm)/dt``."""
    g_l, g_m = gradients(P, x_c, y)
    R_cl, R_cm, K_c = P.R_cl, P.R_cm, P.K_c
    return (
        -R_cl[0] * g_l[0],
        -R_cl[1] * g_l[1],
        -R_cm[0] * (g_m[0] + K_c[0] * x_c[2]),
        -R_cm[1] * (g_m[1] + K_c[1] * x_c[3]),
    )


def storage(P, x_c, y):
    """H_c = Phi_l(z_l) + Phi_m(z_m) + 1/2 ||x_cm||^2_{K_c}."""
    (z_l1, z_l2), (z_m1, z_m2) = errors(P, x_c, y)
    (a_l1, a_l2), (b_l1, b_l2) = P.alpha_l, P.beta_l
    (a_m1, a_m2), (b_m1, b_m2) = P.alpha_m, P.beta_m
    phi_l = saturation.potential(a_l1, b_l1, z_l1) + saturation.potential(a_l2, b_l2, z_l2)
    phi_m = saturation.potential(a_m1, b_m1, z_m1) + saturation.potential(a_m2, b_m2, z_m2)
    (k1, k2), x_cm1, x_cm2 = P.K_c, x_c[2], x_c[3]
    spring = 0.5 * (k1 * x_cm1 * x_cm1 + k2 * x_cm2 * x_cm2)
    return phi_l + phi_m + spring


def gain_conditions(P, plant):
    """Margins of eq. ``schurzeta`` per joint: R_cl - (1/D_l + 1/D_m)/4 > 0."""
    return {
        f"R_cl{i} - (1/D_l{i} + 1/D_m{i})/4 > 0": getattr(P, f"R_cl{i}")
        - 0.25 * (1.0 / getattr(plant, f"D_l{i}") + 1.0 / getattr(plant, f"D_m{i}"))
        for i in (1, 2)
    }
