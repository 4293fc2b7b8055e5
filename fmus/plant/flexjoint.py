"""Port-Hamiltonian model of the two-link planar robot with flexible joints.

Eq. ``sys`` of the paper, with state ``x = (q_l, q_m, p_l, p_m)`` in R^8:

    dq/dt = grad_p H,    dp/dt = -grad_q H - R_2 grad_p H + B tau,
    H = 1/2 p^T M^{-1}(q_l2) p + 1/2 ||q_l - q_m||^2_{K_s}.

======  =======================================  ==========
symbol  meaning                                  unit
======  =======================================  ==========
q_l     link angles                              rad
q_m     motor angles                             rad
p_l     link momenta, M_l(q_l2) dq_l/dt          kg m^2/s
p_m     motor momenta, M_m dq_m/dt               kg m^2/s
v_l     link velocities, M_l^{-1} p_l            rad/s
v_m     motor velocities, M_m^{-1} p_m           rad/s
tau     motor torques, k_tau * clip(i_m, i_max)  N m
======  =======================================  ==========

A current command that is not finite (NaN, +-inf) switches its motor off:
tau = 0 (:func:`motor_torque`), and the FMU's ``fault`` output is 1 from
the step that applies it on.

Because M_l depends on q_l2, grad_{q_l2} H holds the velocity term
-1/2 v_l^T (dM_l/dq_l2) v_l = b sin(q_l2) v_l1 (v_l1 + v_l2).
"""
import dataclasses
import math

from ..numerics import Tolerances
from ..parameters import ParameterError, describe, pair, param, require, require_finite
from ..signals import ANGLES, COMMANDS, RATES, Signal, names

STATE_NAMES = ("q_l1", "q_l2", "q_m1", "q_m2", "p_l1", "p_l2", "p_m1", "p_m2")

#: The plant's signal interface: inputs; what :func:`measured` returns; and every output, in order.
INPUTS = COMMANDS
MEASURED = ANGLES + RATES
OUTPUTS = MEASURED + (
    Signal("H", "J", "Stored energy H(q, p)"),
    Signal("tau_1", "N.m", "Torque applied by motor 1"),
    Signal("tau_2", "N.m", "Torque applied by motor 2"),
    Signal("fault", "1", "1 from the first step with a non-finite current command (that motor off, tau = 0), else 0"),
)
#: Direct feedthrough of :func:`outputs`: output name -> the inputs it depends on at the same instant,
#: without a step. The measured signals and H follow the state alone; tau_i follows its own command, and
#: ``fault`` both commands (it is 1 while either is not finite, before a step latches it).
FEEDTHROUGH = {**dict.fromkeys(names(MEASURED), ()), "H": (), "tau_1": ("i_m1",), "tau_2": ("i_m2",),
               "fault": names(INPUTS)}


@dataclasses.dataclass(frozen=True)
class PlantParameters:
    """Physical parameters (appendix table of the paper) and the amplifier."""

    a1: float = param(0.148, "kg.m2", "Link inertia constant a1 of M_l")
    a2: float = param(0.073, "kg.m2", "Link inertia constant a2 of M_l")
    b: float = param(0.086, "kg.m2", "Link inertia coupling constant b of M_l")
    I_m1: float = param(0.217, "kg.m2", "Moment of inertia of motor 1")
    I_m2: float = param(0.007, "kg.m2", "Moment of inertia of motor 2")
    D_l1: float = param(0.038, "N.m.s/rad", "Viscous damping on link 1")
    D_l2: float = param(0.03, "N.m.s/rad", "Viscous damping on link 2")
    D_m1: float = param(8.435, "N.m.s/rad", "Viscous damping on motor 1")
    D_m2: float = param(0.136, "N.m.s/rad", "Viscous damping on motor 2")
    k_s1: float = param(9.0, "N.m/rad", "Stiffness of joint spring 1")
    k_s2: float = param(4.0, "N.m/rad", "Stiffness of joint spring 2")
    k_tau1: float = param(1.0, "N.m/A", "Torque constant of motor 1 (1 gives the paper's units)")
    k_tau2: float = param(1.0, "N.m/A", "Torque constant of motor 2 (1 gives the paper's units)")
    i_max1: float = param(1.2, "A", "Amplifier current limit of motor 1 (set large to lift it)")
    i_max2: float = param(1.2, "A", "Amplifier current limit of motor 2 (set large to lift it)")

    def __post_init__(self):
        require(self, [f.name for f in dataclasses.fields(self) if not f.name.startswith("i_max")])
        for name in ("i_max1", "i_max2"):  # +inf lifts the limit
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"PlantParameters: {name} = {getattr(self, name)!r} must be > 0", (name,))
        if self.a1 * self.a2 <= self.b**2:
            raise ParameterError(
                f"PlantParameters: a1*a2 = {self.a1 * self.a2:.6g} must exceed b^2 = {self.b**2:.6g}"
                " so that M_l stays positive definite", ("a1", "a2", "b")
            )


@dataclasses.dataclass(frozen=True)
class InitialState:
    """Initial angles and rates of the robot (default: at rest at zero)."""

    q_l1_0: float = param(0.0, "rad", "Initial value of q_l1", robot_angle="initial")
    q_l2_0: float = param(0.0, "rad", "Initial value of q_l2", robot_angle="initial")
    q_m1_0: float = param(0.0, "rad", "Initial value of q_m1", robot_angle="initial")
    q_m2_0: float = param(0.0, "rad", "Initial value of q_m2", robot_angle="initial")
    dq_l1_0: float = param(0.0, "rad/s", "Initial value of dq_l1")
    dq_l2_0: float = param(0.0, "rad/s", "Initial value of dq_l2")
    dq_m1_0: float = param(0.0, "rad/s", "Initial value of dq_m1")
    dq_m2_0: float = param(0.0, "rad/s", "Initial value of dq_m2")

    def __post_init__(self):
        require_finite(self, [f.name for f in dataclasses.fields(self)])

    def state(self, P):
        """The state ``x = (q_l, q_m, p_l, p_m)`` of these angles and rates."""
        q = [self.q_l1_0, self.q_l2_0, self.q_m1_0, self.q_m2_0]
        v = [self.dq_l1_0, self.dq_l2_0, self.dq_m1_0, self.dq_m2_0]
        return q + list(momenta(P, q[1], v))


PARAMETERS = describe(PlantParameters)


#: The plant FMU's parameters, in the order it declares them: physics, initial state, integrator.
FMU_PARAMETERS = (PlantParameters, InitialState, Tolerances)


def link_inertia(P, q_l2):
    """Entries ``(m11, m12, m22)`` of the symmetric link inertia matrix M_l(q_l2)."""
    c = math.cos(q_l2)
    return P.a1 + P.a2 + 2.0 * P.b * c, P.a2 + P.b * c, P.a2


def velocities(P, x):
    """Velocities ``(v_l1, v_l2, v_m1, v_m2) = M^{-1}(q_l2) p`` [rad/s]."""
    m11, m12, m22 = link_inertia(P, x[1])
    det = m11 * m22 - m12 * m12
    p_l1, p_l2, p_m1, p_m2 = x[4:8]
    return (
        (m22 * p_l1 - m12 * p_l2) / det,
        (m11 * p_l2 - m12 * p_l1) / det,
        p_m1 / P.I_m1,
        p_m2 / P.I_m2,
    )


def momenta(P, q_l2, v):
    """Momenta ``p = M(q_l2) v`` for velocities ``v = (v_l1, v_l2, v_m1, v_m2)``."""
    m11, m12, m22 = link_inertia(P, q_l2)
    return (m11 * v[0] + m12 * v[1], m12 * v[0] + m22 * v[1], P.I_m1 * v[2], P.I_m2 * v[3])


def hamiltonian(P, x):
    """Stored energy H(q, p) [J]: kinetic plus spring energy; +inf where it overflows (H >= 0)."""
    v = velocities(P, x)
    kinetic = 0.5 * sum(pi * vi for pi, vi in zip(x[4:8], v))
    try:
        spring = 0.5 * (P.k_s1 * (x[0] - x[2]) ** 2 + P.k_s2 * (x[1] - x[3]) ** 2)
    except OverflowError:  # float ** raises where * would give inf
        return math.inf
    return kinetic + spring


def _amplifier(i_m, i_max):
    """The current the amplifier delivers: ``i_m`` clipped to ``i_max``, none for a non-finite command."""
    return max(-i_max, min(i_max, i_m)) if math.isfinite(i_m) else 0.0


def motor_torque(P, i_m1, i_m2):
    """Applied torques ``tau_i = k_tau_i clip(i_m_i, -i_max_i, i_max_i)`` [N m].

    A non-finite command (NaN, +-inf) gives ``tau_i = 0``: that motor is off.
    (Without the check, ``clip(nan)`` would be ``i_max``: full torque.)
    """
    return P.k_tau1 * _amplifier(i_m1, P.i_max1), P.k_tau2 * _amplifier(i_m2, P.i_max2)


def non_finite_commands(i_m):
    """The commands of ``i_m = (i_m1, i_m2)`` that are not finite, as ``(name, value)`` pairs.

    Parameters
    ----------
    i_m : sequence of float
        The current commands, in the order of :data:`INPUTS`.

    Returns
    -------
    list of tuple
        ``(name, value)`` for each command whose motor :func:`motor_torque` switches off.
    """
    return [(signal.name, value) for signal, value in zip(INPUTS, i_m) if not math.isfinite(value)]


def derivatives(P, x, tau):
    """Right-hand side of eq. ``sys``: ``dx/dt`` for state ``x`` and torques ``tau``."""
    q_l1, q_l2, q_m1, q_m2 = x[0:4]
    v_l1, v_l2, v_m1, v_m2 = velocities(P, x)
    spring1 = P.k_s1 * (q_l1 - q_m1)
    spring2 = P.k_s2 * (q_l2 - q_m2)
    kinetic_q_l2 = P.b * math.sin(q_l2) * v_l1 * (v_l1 + v_l2)
    return [
        v_l1,
        v_l2,
        v_m1,
        v_m2,
        -spring1 - P.D_l1 * v_l1,
        -spring2 - kinetic_q_l2 - P.D_l2 * v_l2,
        spring1 - P.D_m1 * v_m1 + tau[0],
        spring2 - P.D_m2 * v_m2 + tau[1],
    ]


def measured(P, x):
    """The signals of :data:`MEASURED` (angles, then their rates) at state ``x``."""
    return (*x[0:4], *velocities(P, x))


def outputs(P, x, i_m, faulted=False):
    """Every output of :data:`OUTPUTS`, in order, at state ``x`` with commands ``i_m = (i_m1, i_m2)``.

    ``faulted`` says that an earlier step applied a non-finite command: ``fault`` stays 1 (the FMU
    latches it); it is also 1 while a command in ``i_m`` is not finite.
    """
    fault = 1.0 if faulted or non_finite_commands(i_m) else 0.0
    return (*measured(P, x), hamiltonian(P, x), *motor_torque(P, *i_m), fault)


def power_flows(P, x, tau):
    """``(dissipated, supplied)`` power [W]: v^T R_2 v and v_m^T tau.

    Along any solution dH/dt = supplied - dissipated (the energy balance).
    """
    v = velocities(P, x)
    D = pair(P, "D_l") + pair(P, "D_m")
    dissipated = sum(d * vi * vi for d, vi in zip(D, v))
    return dissipated, v[2] * tau[0] + v[3] * tau[1]
