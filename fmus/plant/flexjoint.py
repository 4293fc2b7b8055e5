"""Port-Hamiltonian model of the two-link planar robot with flexible joints.

Eq. ``sys`` of the paper, with state ``x = (q_l, q_m, p_l, p_m)`` in R^8:

    dq/dt = grad_p H,    dp/dt = -grad_q H - R_2 grad_p H + B (tau + F_f),
    H = 1/2 p^T M^{-1}(q_l2) p + 1/2 ||q_l - q_m||^2_{K_s}.

======  ===========================================  ==========
symbol  meaning                                      unit
======  ===========================================  ==========
q_l     link angles                                  rad
q_m     motor angles                                 rad
p_l     link momenta, M_l(q_l2) dq_l/dt              kg m^2/s
p_m     motor momenta, M_m dq_m/dt                   kg m^2/s
v_l     link velocities, M_l^{-1} p_l                rad/s
v_m     motor velocities, M_m^{-1} p_m               rad/s
tau     motor torques, k_tau clip(dz(i_m), i_max)    N m
i_dz    amplifier dead zone                          A
T       other torques on a motor, k_s (q_l-q_m)+tau  N m
F_f     motor friction torques (:mod:`.friction`)    N m
======  ===========================================  ==========

The amplifier delivers ``clip(dz(i_m), -i_max, i_max)`` with the dead zone
``dz(i) = sign(i) max(|i| - i_dz, 0)``: no torque while ``|i_m| <= i_dz``.
The friction ``F_f`` (Stribeck slip, exact stick; :mod:`.friction`) is 0 by
default (``F_s = F_c = 0``): the plant is then eq. ``sys`` as published, and
:func:`fmus.plant.motion.step` integrates it exactly as before friction existed.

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
from . import friction

STATE_NAMES = ("q_l1", "q_l2", "q_m1", "q_m2", "p_l1", "p_l2", "p_m1", "p_m2")

#: The plant's signal interface: inputs; what :func:`measured` returns; and every output, in order.
INPUTS = COMMANDS
MEASURED = ANGLES + RATES
OUTPUTS = MEASURED + (
    Signal("H", "J", "Stored energy H(q, p)"),
    Signal("tau_1", "N.m", "Torque applied by motor 1"),
    Signal("tau_2", "N.m", "Torque applied by motor 2"),
    Signal("F_f1", "N.m", "Friction torque on motor 1 (opposes its motion; holds it while stuck)"),
    Signal("F_f2", "N.m", "Friction torque on motor 2 (opposes its motion; holds it while stuck)"),
    Signal("stuck1", "1", "1 while motor 1 is stuck (at rest, held by friction: the mode of the last step), else 0"),
    Signal("stuck2", "1", "1 while motor 2 is stuck (at rest, held by friction: the mode of the last step), else 0"),
    Signal("fault", "1", "1 from the first step with a non-finite current command (that motor off, tau = 0), else 0"),
)
#: Direct feedthrough of :func:`outputs`: output name -> the inputs it depends on at the same instant,
#: without a step. The measured signals and H follow the state alone; tau_i follows its own command, and
#: so does F_f_i (a stuck motor's friction balances tau_i); stuck_i is the mode, a state; ``fault``
#: follows both commands (it is 1 while either is not finite, before a step latches it).
FEEDTHROUGH = {**dict.fromkeys(names(MEASURED), ()), "H": (), "tau_1": ("i_m1",), "tau_2": ("i_m2",),
               "F_f1": ("i_m1",), "F_f2": ("i_m2",), "stuck1": (), "stuck2": (), "fault": names(INPUTS)}
#: Fields of :class:`PlantParameters` that may be 0 (finite and >= 0).
_NON_NEGATIVE = ("i_dz1", "i_dz2", "F_s1", "F_s2", "F_c1", "F_c2")
#: The mode of a plant without friction: no motor is ever stuck (see :func:`settled_mode`).
FREE = (1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class PlantParameters:
    """Physical parameters (appendix table of the paper), the amplifier and the motor friction."""

    a1: float = param(0.148, "kg.m2", "Link inertia constant a1 of M_l", minimum=0.0)
    a2: float = param(0.073, "kg.m2", "Link inertia constant a2 of M_l", minimum=0.0)
    b: float = param(0.086, "kg.m2", "Link inertia coupling constant b of M_l", minimum=0.0)
    I_m1: float = param(0.217, "kg.m2", "Moment of inertia of motor 1", minimum=0.0)
    I_m2: float = param(0.007, "kg.m2", "Moment of inertia of motor 2", minimum=0.0)
    D_l1: float = param(0.038, "N.m.s/rad", "Viscous damping on link 1", minimum=0.0)
    D_l2: float = param(0.03, "N.m.s/rad", "Viscous damping on link 2", minimum=0.0)
    D_m1: float = param(8.435, "N.m.s/rad", "Viscous damping on motor 1", minimum=0.0)
    D_m2: float = param(0.136, "N.m.s/rad", "Viscous damping on motor 2", minimum=0.0)
    k_s1: float = param(9.0, "N.m/rad", "Stiffness of joint spring 1", minimum=0.0)
    k_s2: float = param(4.0, "N.m/rad", "Stiffness of joint spring 2", minimum=0.0)
    k_tau1: float = param(1.0, "N.m/A", "Torque constant of motor 1 (1 gives the paper's units)", minimum=0.0)
    k_tau2: float = param(1.0, "N.m/A", "Torque constant of motor 2 (1 gives the paper's units)", minimum=0.0)
    i_max1: float = param(1.2, "A", "Amplifier current limit of motor 1 (set large to lift it)", minimum=0.0)
    i_max2: float = param(1.2, "A", "Amplifier current limit of motor 2 (set large to lift it)", minimum=0.0)
    i_dz1: float = param(0.0, "A", "Amplifier dead zone of motor 1: no torque while |i_m1| <= i_dz1", minimum=0.0)
    i_dz2: float = param(0.0, "A", "Amplifier dead zone of motor 2: no torque while |i_m2| <= i_dz2", minimum=0.0)
    F_s1: float = param(0.0, "N.m", "Static (breakaway) friction torque of motor 1", minimum=0.0)
    F_s2: float = param(0.0, "N.m", "Static (breakaway) friction torque of motor 2", minimum=0.0)
    F_c1: float = param(0.0, "N.m", "Coulomb friction torque of motor 1 (at most F_s1)", minimum=0.0)
    F_c2: float = param(0.0, "N.m", "Coulomb friction torque of motor 2 (at most F_s2)", minimum=0.0)
    v_s1: float = param(0.01, "rad/s", "Stribeck velocity of motor 1 (> 0 where F_s1 > F_c1)")
    v_s2: float = param(0.01, "rad/s", "Stribeck velocity of motor 2 (> 0 where F_s2 > F_c2)")

    def __post_init__(self):
        special = ("i_max1", "i_max2", "v_s1", "v_s2", *_NON_NEGATIVE)
        require(self, [f.name for f in dataclasses.fields(self) if f.name not in special])
        for name in ("i_max1", "i_max2"):  # +inf lifts the limit
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"PlantParameters: {name} = {getattr(self, name)!r} must be > 0", (name,))
        require(self, _NON_NEGATIVE, positive=False)
        for i in "12":
            F_s, F_c, v_s = (getattr(self, f"{stem}{i}") for stem in ("F_s", "F_c", "v_s"))
            if F_c > F_s:
                raise ParameterError(f"PlantParameters: F_c{i} = {F_c!r} must not exceed F_s{i} = {F_s!r}"
                                     " (the Coulomb level lies at or below the breakaway torque)",
                                     (f"F_c{i}", f"F_s{i}"))
            if not math.isfinite(v_s) or (F_s > F_c and v_s <= 0.0):
                raise ParameterError(f"PlantParameters: v_s{i} = {v_s!r} must be finite, and > 0 where F_s{i} > F_c{i}"
                                     f" (here F_s{i} = {F_s!r}, F_c{i} = {F_c!r})", (f"v_s{i}",))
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
    p_l1, p_l2, p_m1, p_m2 = x[4], x[5], x[6], x[7]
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


def hamiltonian(P, x, v=None):
    """Stored energy H(q, p) [J]: kinetic plus spring energy (+inf where it overflows).

    ``v`` is :func:`velocities` at ``x``, if the caller has it already. The squares are products,
    which round alike wherever these functions run (``d ** 2`` is the C library's ``pow``, which
    a compiler replaces by ``d * d``).
    """
    v = velocities(P, x) if v is None else v
    kinetic = 0.5 * (x[4] * v[0] + x[5] * v[1] + x[6] * v[2] + x[7] * v[3])
    d1, d2 = x[0] - x[2], x[1] - x[3]
    return kinetic + 0.5 * (P.k_s1 * (d1 * d1) + P.k_s2 * (d2 * d2))


def _amplifier(i_m, i_max, i_dz):
    """The current the amplifier delivers: the dead zone, then the clip to ``i_max``; none for a non-finite command.

    ``copysign(max(|i| - i_dz, 0), i)`` is ``i`` itself, bit for bit, where ``i_dz = 0``.
    """
    return max(-i_max, min(i_max, math.copysign(max(abs(i_m) - i_dz, 0.0), i_m))) if math.isfinite(i_m) else 0.0


def motor_torque(P, i_m1, i_m2):
    """Applied torques ``tau_i = k_tau_i clip(dz_i(i_m_i), -i_max_i, i_max_i)`` [N m].

    The dead zone comes first: ``dz(i) = 0`` while ``|i| <= i_dz``, else ``i - sign(i) i_dz``; so the
    largest torque stays ``k_tau i_max``, reached from ``|i_m| = i_max + i_dz`` on.
    A non-finite command (NaN, +-inf) gives ``tau_i = 0``: that motor is off.
    (Without the check, ``clip(nan)`` would be ``i_max``: full torque.)
    """
    return P.k_tau1 * _amplifier(i_m1, P.i_max1, P.i_dz1), P.k_tau2 * _amplifier(i_m2, P.i_max2, P.i_dz2)


def commands_finite(i_m):
    """True if both commands of ``i_m = (i_m1, i_m2)`` are finite (else :func:`motor_torque` switches a motor off).

    Parameters
    ----------
    i_m : sequence of float
        The current commands, in the order of :data:`INPUTS`.

    Returns
    -------
    bool
    """
    return math.isfinite(i_m[0]) and math.isfinite(i_m[1])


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
    if commands_finite(i_m):  # the usual case, without a list per command
        return []
    return [(signal.name, value) for signal, value in zip(INPUTS, i_m) if not math.isfinite(value)]


def derivatives(P, x, tau):
    """Right-hand side of eq. ``sys``: ``dx/dt`` for state ``x`` and torques ``tau``."""
    q_l1, q_l2, q_m1, q_m2 = x[0], x[1], x[2], x[3]
    v_l1, v_l2, v_m1, v_m2 = velocities(P, x)
    spring1 = P.k_s1 * (q_l1 - q_m1)
    spring2 = P.k_s2 * (q_l2 - q_m2)
    kinetic_q_l2 = P.b * math.sin(q_l2) * v_l1 * (v_l1 + v_l2)
    return (
        v_l1,
        v_l2,
        v_m1,
        v_m2,
        -spring1 - P.D_l1 * v_l1,
        -spring2 - kinetic_q_l2 - P.D_l2 * v_l2,
        spring1 - P.D_m1 * v_m1 + tau[0],
        spring2 - P.D_m2 * v_m2 + tau[1],
    )


def other_torques(P, x, tau):
    """``T_i = k_s_i (q_l_i - q_m_i) + tau_i`` [N m]: the torques on motor i besides viscous damping and friction."""
    return P.k_s1 * (x[0] - x[2]) + tau[0], P.k_s2 * (x[1] - x[3]) + tau[1]


def has_friction(P):
    """True if a motor has friction (``F_s > 0``; then ``F_c <= F_s``): the plant is then a hybrid system.

    Parameters
    ----------
    P : PlantParameters

    Returns
    -------
    bool
    """
    return P.F_s1 > 0.0 or P.F_s2 > 0.0


def settled_mode(P, x, tau, mode):
    """The mode a step starts in (:func:`friction.settled` per motor with friction; the others keep theirs).

    Parameters
    ----------
    P : PlantParameters
    x : sequence of float
        The state.
    tau : tuple of float
        The applied torques [N m].
    mode : sequence of float
        Per motor, :data:`friction.STUCK` or the slip direction; :data:`FREE` where there is no other.

    Returns
    -------
    tuple of float
        The mode; a motor without friction is never stuck.
    """
    T1, T2 = other_torques(P, x, tau)
    return (friction.settled(x[6], T1, P.F_s1) if P.F_s1 > 0.0 else mode[0],
            friction.settled(x[7], T2, P.F_s2) if P.F_s2 > 0.0 else mode[1])


def friction_torques(P, x, tau, mode):
    """The friction torques ``(F_f1, F_f2)`` [N m] on the motors in ``mode`` (0 on a motor without friction)."""
    if not has_friction(P):
        return 0.0, 0.0
    T1, T2 = other_torques(P, x, tau)
    F_f1 = friction.friction_torque(mode[0], x[6] / P.I_m1, T1, P.F_s1, P.F_c1, P.v_s1) if P.F_s1 > 0.0 else 0.0
    F_f2 = friction.friction_torque(mode[1], x[7] / P.I_m2, T2, P.F_s2, P.F_c2, P.v_s2) if P.F_s2 > 0.0 else 0.0
    return F_f1, F_f2


def derivatives_in_mode(P, x, tau, mode):
    """Eq. ``sys`` with friction: :func:`derivatives` plus ``F_f`` on the motor momenta; a stuck motor stays put.

    A stuck motor's ``dq_m/dt`` and ``dp_m/dt`` are exactly 0 (its friction balances ``T``), so the
    integrator leaves its ``q_m`` and ``p_m`` unchanged bit for bit.
    """
    dx, (T1, T2) = derivatives(P, x, tau), other_torques(P, x, tau)
    dq_m1, dp_m1 = _motor_in_mode(mode[0], dx[2], dx[6], T1, P.F_s1, P.F_c1, P.v_s1)
    dq_m2, dp_m2 = _motor_in_mode(mode[1], dx[3], dx[7], T2, P.F_s2, P.F_c2, P.v_s2)
    return dx[0], dx[1], dq_m1, dq_m2, dx[4], dx[5], dp_m1, dp_m2


def _motor_in_mode(mode, dq_m, dp_m, T, F_s, F_c, v_s):
    """``(dq_m/dt, dp_m/dt)`` of one motor: as without friction where it has none, 0 while stuck, else plus ``F_f``."""
    if not F_s > 0.0:
        return dq_m, dp_m
    if mode == friction.STUCK:
        return 0.0, 0.0
    return dq_m, dp_m + friction.friction_torque(mode, dq_m, T, F_s, F_c, v_s)


def check_mode(P, x, mode):
    """Raise ValueError unless ``mode`` is a mode of the plant at state ``x`` (for a restored FMU state).

    Parameters
    ----------
    P : PlantParameters
    x : sequence of float
        The state.
    mode : sequence of float
        Per motor, -1, 0 (stuck) or +1.

    Raises
    ------
    ValueError
        A value other than -1, 0, 1; a motor without friction stuck; a stuck motor with ``p_m != 0``.
    """
    with_friction = {i for i, F_s in enumerate((P.F_s1, P.F_s2)) if F_s > 0.0}
    for i, m in enumerate(mode):
        if m not in (-1.0, friction.STUCK, 1.0):
            raise ValueError(f"mode[{i}] = {m!r} must be -1, 0 (stuck) or 1")
        if m == friction.STUCK and (i not in with_friction or x[6 + i] != 0.0):
            raise ValueError(f"mode[{i}] = 0 (stuck) needs friction on motor {i + 1} and p_m{i + 1} = 0")


def measured(P, x, v=None):
    """The signals of :data:`MEASURED` (angles, then their rates) at state ``x`` (``v`` as in :func:`hamiltonian`)."""
    return (x[0], x[1], x[2], x[3]) + (velocities(P, x) if v is None else v)


def outputs(P, x, i_m, faulted=False, mode=None, tau=None):
    """Every output of :data:`OUTPUTS`, in order, at state ``x`` with commands ``i_m = (i_m1, i_m2)``.

    :data:`MEASURED` (the angles, which are the state itself, ``x[0:4]``, and their rates), then
    :func:`derived_outputs`; the FMU can compute the three groups apart, so that a read of the
    angles alone computes nothing.
    """
    v = velocities(P, x)
    return measured(P, x, v) + derived_outputs(P, x, i_m, faulted, mode, tau, v)


def derived_outputs(P, x, i_m, faulted=False, mode=None, tau=None, v=None):
    """The outputs of :data:`OUTPUTS` after :data:`MEASURED`, in order: H, tau, F_f, stuck, fault.

    ``faulted`` says that an earlier step applied a non-finite command: ``fault`` stays 1 (the FMU
    latches it); it is also 1 while a command in ``i_m`` is not finite. ``mode`` is the friction mode
    the last step ended in; None takes the one the state and commands imply (:func:`settled_mode`).
    ``tau`` is :func:`motor_torque` of ``i_m``, and ``v`` :func:`velocities` at ``x``, if the caller has them.
    """
    fault = 1.0 if faulted or not commands_finite(i_m) else 0.0
    tau = motor_torque(P, i_m[0], i_m[1]) if tau is None else tau
    mode = settled_mode(P, x, tau, FREE) if mode is None else mode
    stuck = (1.0 if mode[0] == friction.STUCK else 0.0, 1.0 if mode[1] == friction.STUCK else 0.0)
    return (hamiltonian(P, x, v),) + tau + friction_torques(P, x, tau, mode) + stuck + (fault,)


def power_flows(P, x, tau, mode=None):
    """``(dissipated, supplied)`` power [W]: ``v^T R_2 v - F_f^T v_m`` and ``v_m^T tau``.

    Friction dissipates ``-F_f_i v_m_i >= 0`` (0 while stuck). Along any solution
    dH/dt = supplied - dissipated (the energy balance). ``mode`` as in :func:`outputs`.
    """
    v = velocities(P, x)
    D = pair(P, "D_l") + pair(P, "D_m")
    F_f = friction_torques(P, x, tau, settled_mode(P, x, tau, FREE) if mode is None else mode)
    dissipated = sum(d * vi * vi for d, vi in zip(D, v)) - (F_f[0] * v[2] + F_f[1] * v[3])
    return dissipated, v[2] * tau[0] + v[3] * tau[1]
