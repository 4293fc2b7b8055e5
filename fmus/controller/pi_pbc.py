"""The PI-PBC of Prop. 1 (eq. ``upi``), on measured or estimated velocities.

    u = -K_Pm v_m - K_I (q_m - q_*) - K_Pl v_l

with diagonal gains and (v_l, v_m) the velocities (dq_l, dq_m). Closed-loop
storage H_PI = H + 1/2 ||q_m - q_*||^2_{K_I} (eq. ``Hpi``), so this
controller's part is H_c = 1/2 ||q_m - q_*||^2_{K_I}.

======  ===============================  =======
symbol  meaning                          unit
======  ===============================  =======
K_Pm    motor-velocity gain              A.s/rad
K_Pl    link-velocity gain               A.s/rad
K_I     motor-position (integral) gain   A/rad
q_ref   set point q_*                    rad
v       velocity the law uses            rad/s
======  ===============================  =======

The paper publishes no PI gains. The defaults satisfy eq. ``pigains`` with
margin: D_m + K_Pm - K_Pl^2 / (4 D_l) is 2.86 (joint 1) and 0.30 (joint 2).
From rest they bring the robot within 5e-3 rad of q_* = (-1, 1) in 20 s;
the plant's 1.2 A amplifier clips motor 1 during the first seconds (motor 1
is heavily damped, D_m1 = 8.4 N m s/rad, so it needs the large K_I1).

**Velocities.** Eq. ``upi`` needs the rates, which the robot's encoders do not
give. ``velocity_source`` says where v comes from, per angle, at the
communication points t_k (t_k - t_{k-1} = h_k, the FMU's last step):

- ``"measured"`` (default): v = the inputs dq_*;
- ``"difference"``: the backward difference v_k = (q_k - q_{k-1}) / h_k;
- ``"filtered"``: the filtered derivative s / (tau_v s + 1) of q, discretised
  exactly for q held over each step (zero-order hold, as the FMU holds its
  inputs): with the filter state z,

      dz/dt = (q - z) / tau_v,   v = (q - z) / tau_v,
      z_{k+1} = q_k + (z_k - q_k) exp(-h_{k+1} / tau_v).

======  ====================================================  =====
symbol  meaning                                               unit
======  ====================================================  =====
q_k     angle input at t_k (held over [t_k, t_{k+1}))         rad
h_k     length of the step that ended at t_k                  s
v_k     velocity estimate at t_k                              rad/s
z_k     filter state at t_k (a low-passed angle)              rad
tau_v   filter time constant (cut-off 1 / (2 pi tau_v))       s
======  ====================================================  =====

**First sample.** Until the first step the estimator has no past: q_{k-1}
and z follow the input, so v = 0 there in either estimated mode
(z_0 = q_0, the filter starts at rest on the first angle). The first step
latches q_0 and its length h_1; the filter then starts from z = q_0, so
z_1 = q_0 as well. The estimates read the current angles (direct
feedthrough), and the rate inputs are then not read at all
(:func:`used_inputs`).
"""
import collections
import dataclasses
import math

from ..parameters import choice, describe, param, require, require_choices, require_finite, store_pairs
from ..signals import ANGLES, RATES, Signal, measured, names

INPUT_SIGNALS = measured(ANGLES + RATES)
STATE_SIGNALS = ()
INPUTS, STATES = names(INPUT_SIGNALS), names(STATE_SIGNALS)
#: The velocities the law uses, reported as outputs after H_c, in the order of the rate inputs.
VELOCITY_SIGNALS = tuple(
    Signal("v_" + a.name[2:], "rad/s", f"Velocity of {a.name} the law uses: the input {r.name}, or its estimate"
                                        f" from {a.name} (see velocity_source)")
    for a, r in zip(ANGLES, RATES))
#: Direct feedthrough of :func:`control`, :func:`storage` and the velocities: the inputs each output depends
#: on at the same instant. One model description serves every ``velocity_source``, so it declares both: the
#: velocity of an angle reads its rate input (measured) or the angle itself (estimated). The gains are
#: diagonal, so u_i reads joint i's velocities and its motor angle; H_c reads the motor angles.
FEEDTHROUGH = {
    "i_m1": ("q_l1", "q_m1", "dq_l1", "dq_m1"), "i_m2": ("q_l2", "q_m2", "dq_l2", "dq_m2"),
    "H_c": ("q_m1", "q_m2"),
    **{v.name: (a.name, r.name) for v, a, r in zip(VELOCITY_SIGNALS, ANGLES, RATES)},
}

#: The estimator's memory between communication points, part of the FMU state: ``started`` (a step has
#: latched it; before, q_prev and z follow the input), ``q_prev`` (q_{k-1}, the angles held over the
#: last step), ``h_prev`` (h_k, that step's length [s]) and ``z`` (the filter state z_k [rad]); tuples in
#: the order of the angles.
Memory = collections.namedtuple("Memory", "started q_prev h_prev z")
#: Before any step: nothing latched.
START = Memory(False, (0.0,) * len(ANGLES), 0.0, (0.0,) * len(ANGLES))


@dataclasses.dataclass(frozen=True)
class Parameters:
    """Gains and set point of the PI-PBC, and where its velocities come from."""

    K_Pm1: float = param(1.0, "A.s/rad", "Motor 1 velocity gain K_Pm", minimum=0.0)
    K_Pm2: float = param(0.5, "A.s/rad", "Motor 2 velocity gain K_Pm", minimum=0.0)
    K_Pl1: float = param(1.0, "A.s/rad", "Link 1 velocity gain K_Pl")
    K_Pl2: float = param(0.2, "A.s/rad", "Link 2 velocity gain K_Pl")
    K_I1: float = param(3.0, "A/rad", "Motor 1 position gain K_I", minimum=0.0)
    K_I2: float = param(1.0, "A/rad", "Motor 2 position gain K_I", minimum=0.0)
    q_ref1: float = param(-1.0, "rad", "Set point q_* of link 1", robot_angle="set point")
    q_ref2: float = param(1.0, "rad", "Set point q_* of link 2", robot_angle="set point")
    velocity_source: str = choice(
        "measured", ("measured", "difference", "filtered"),
        "Where the velocities come from: 'measured' (the inputs dq_*), 'difference' (backward difference"
        " of the angles over the last step) or 'filtered' (s/(tau_v s + 1) of the angles, exact for held"
        " inputs); the estimates are 0 until the first step")
    # about the 40 Hz cut-off of the velocity filters of Quanser's controllers (see the paper notes)
    tau_v: float = param(0.004, "s", "Time constant tau_v of the filtered derivative, velocity_source 'filtered'",
                         minimum=0.0)

    def __post_init__(self):
        require(self, ("K_Pm1", "K_Pm2", "K_I1", "K_I2", "tau_v"))
        require_finite(self, ("K_Pl1", "K_Pl2", "q_ref1", "q_ref2"))
        require_choices(self)
        store_pairs(self, PAIRS)  # P.K_Pm = (K_Pm1, K_Pm2), ...: what the equations read


#: The per-joint parameters, each stored as a pair ``P.<stem> = (<stem>1, <stem>2)``.
PAIRS = ("K_Pm", "K_Pl", "K_I", "q_ref")


PARAMETERS = describe(Parameters)


def used_inputs(P):
    """The inputs the PI-PBC reads with parameters ``P``; the others may stay unconnected.

    Parameters
    ----------
    P : Parameters

    Returns
    -------
    tuple of str
        Every name of :data:`INPUTS` for ``velocity_source`` ``"measured"``; the angles
        ``q_l1 q_l2 q_m1 q_m2`` for ``"difference"`` and ``"filtered"``, which estimate the
        velocities from them. In the order of :data:`INPUTS`.
    """
    return INPUTS if P.velocity_source == "measured" else names(ANGLES)


def velocities(P, memory, q, dq):
    """The velocities v the law uses at a communication point [rad/s].

    Parameters
    ----------
    P : Parameters
    memory : Memory
        The estimator's memory at this point (:data:`START` before the first step).
    q, dq : sequence of float
        The angle inputs [rad] and the rate inputs [rad/s], in the order of :data:`ANGLES`.

    Returns
    -------
    tuple of float
        ``dq`` itself ("measured"); 0 before the first step; else (q - q_prev) / h_prev
        ("difference") or (q - z) / tau_v ("filtered"), per angle.
    """
    source = P.velocity_source
    if source == "measured":
        return dq[0], dq[1], dq[2], dq[3]
    if not memory.started:
        return 0.0, 0.0, 0.0, 0.0
    if source == "difference":
        h, before = memory.h_prev, memory.q_prev
        return (q[0] - before[0]) / h, (q[1] - before[1]) / h, (q[2] - before[2]) / h, (q[3] - before[3]) / h
    tau_v, z = P.tau_v, memory.z
    return (q[0] - z[0]) / tau_v, (q[1] - z[1]) / tau_v, (q[2] - z[2]) / tau_v, (q[3] - z[3]) / tau_v


def next_memory(P, memory, q, h):
    """The estimator's memory after a step of length ``h`` with the angles ``q`` held over it.

    Parameters
    ----------
    P : Parameters
    memory : Memory
        The memory at the start of the step.
    q : sequence of float
        The angles held over the step [rad].
    h : float
        The step's length [s], > 0.

    Returns
    -------
    Memory
        ``started`` true, ``q_prev = q``, ``h_prev = h`` and the filter state advanced exactly,
        z <- q + (z - q) exp(-h / tau_v), from z = q on the first step.
    """
    decay = math.exp(-h / P.tau_v)
    z = memory.z if memory.started else (q[0], q[1], q[2], q[3])
    return Memory(True, (q[0], q[1], q[2], q[3]), h,
                  (q[0] + (z[0] - q[0]) * decay, q[1] + (z[1] - q[1]) * decay,
                   q[2] + (z[2] - q[2]) * decay, q[3] + (z[3] - q[3]) * decay))


def control(P, x_c, y):
    """Eq. ``upi``: the motor command ``(u_1, u_2)`` [A].

    ``y`` holds the angles, then the velocities to use in the order of the rate inputs: measured,
    or estimated by :func:`velocities`.
    """
    q_m1, q_m2, dq_l1, dq_l2, dq_m1, dq_m2 = y[2:8]
    (K_Pm1, K_Pm2), (K_I1, K_I2), (K_Pl1, K_Pl2), (r1, r2) = P.K_Pm, P.K_I, P.K_Pl, P.q_ref
    return (
        -K_Pm1 * dq_m1 - K_I1 * (q_m1 - r1) - K_Pl1 * dq_l1,
        -K_Pm2 * dq_m2 - K_I2 * (q_m2 - r2) - K_Pl2 * dq_l2,
    )


def equilibrium_states(P):
    """The PI-PBC has no state."""
    return []


def state_derivative(P, x_c, y):
    """The PI-PBC of Prop. 1 has no state."""
    return ()


def storage(P, x_c, y):
    """H_c = 1/2 ||q_m - q_*||^2_{K_I} [J with k_tau = 1 N m/A]."""
    (K_I1, K_I2), (r1, r2) = P.K_I, P.q_ref
    e1, e2 = y[2] - r1, y[3] - r2
    return 0.5 * (K_I1 * (e1 * e1) + K_I2 * (e2 * e2))  # products, not ** 2: see flexjoint.hamiltonian


def gain_conditions(P, plant):
    """Margins of eq. ``pigains`` per joint; each holds when its margin is > 0."""
    out = {}
    for i in (1, 2):
        K_Pm, K_Pl, K_I = getattr(P, f"K_Pm{i}"), getattr(P, f"K_Pl{i}"), getattr(P, f"K_I{i}")
        D_l, D_m = getattr(plant, f"D_l{i}"), getattr(plant, f"D_m{i}")
        out[f"K_Pm{i} > 0"] = K_Pm
        out[f"K_I{i} > 0"] = K_I
        out[f"D_m{i} + K_Pm{i} - K_Pl{i}^2/(4 D_l{i}) > 0"] = D_m + K_Pm - K_Pl**2 / (4.0 * D_l)
    return out
