"""The PI-PBC of Prop. 1 (eq. ``upi``), which needs velocities.

    u = -K_Pm dq_m - K_I (q_m - q_*) - K_Pl dq_l

with diagonal gains. Closed-loop storage H_PI = H + 1/2 ||q_m - q_*||^2_{K_I}
(eq. ``Hpi``), so this controller's part is H_c = 1/2 ||q_m - q_*||^2_{K_I}.

======  ===============================  =======
symbol  meaning                          unit
======  ===============================  =======
K_Pm    motor-velocity gain              A.s/rad
K_Pl    link-velocity gain               A.s/rad
K_I     motor-position (integral) gain   A/rad
q_ref   set point q_*                    rad
======  ===============================  =======

The paper publishes no PI gains. The defaults satisfy eq. ``pigains`` with
margin: D_m + K_Pm - K_Pl^2 / (4 D_l) is 2.86 (joint 1) and 0.30 (joint 2).
From rest they bring the robot within 5e-3 rad of q_* = (-1, 1) in 20 s;
the plant's 1.2 A amplifier clips motor 1 during the first seconds (motor 1
is heavily damped, D_m1 = 8.4 N m s/rad, so it needs the large K_I1).
"""
import dataclasses

from ..parameters import describe, pair, param, require, require_finite
from ..signals import ANGLES, RATES, measured, names

INPUT_SIGNALS = measured(ANGLES + RATES)
STATE_SIGNALS = ()
INPUTS, STATES = names(INPUT_SIGNALS), names(STATE_SIGNALS)
#: Direct feedthrough of :func:`control` and :func:`storage`: the inputs each output depends on at the same
#: instant. The gains are diagonal, so u_i reads joint i's motor angle and both its rates; H_c reads the
#: motor angles. No output reads the link angles.
FEEDTHROUGH = {"i_m1": ("q_m1", "dq_l1", "dq_m1"), "i_m2": ("q_m2", "dq_l2", "dq_m2"), "H_c": ("q_m1", "q_m2")}


@dataclasses.dataclass(frozen=True)
class Parameters:
    """Gains and set point of the PI-PBC."""

    K_Pm1: float = param(1.0, "A.s/rad", "Motor 1 velocity gain K_Pm")
    K_Pm2: float = param(0.5, "A.s/rad", "Motor 2 velocity gain K_Pm")
    K_Pl1: float = param(1.0, "A.s/rad", "Link 1 velocity gain K_Pl")
    K_Pl2: float = param(0.2, "A.s/rad", "Link 2 velocity gain K_Pl")
    K_I1: float = param(3.0, "A/rad", "Motor 1 position gain K_I")
    K_I2: float = param(1.0, "A/rad", "Motor 2 position gain K_I")
    q_ref1: float = param(-1.0, "rad", "Set point q_* of link 1", robot_angle="set point")
    q_ref2: float = param(1.0, "rad", "Set point q_* of link 2", robot_angle="set point")

    def __post_init__(self):
        require(self, ("K_Pm1", "K_Pm2", "K_I1", "K_I2"))
        require_finite(self, ("K_Pl1", "K_Pl2", "q_ref1", "q_ref2"))


PARAMETERS = describe(Parameters)


def control(P, x_c, y):
    """Eq. ``upi``: the motor command ``(u_1, u_2)`` [A]."""
    q_m, dq_l, dq_m = y[2:4], y[4:6], y[6:8]
    return tuple(
        -P_m * dqm - K_i * (qm - qr) - P_l * dql
        for P_m, K_i, P_l, qm, qr, dql, dqm in zip(
            pair(P, "K_Pm"), pair(P, "K_I"), pair(P, "K_Pl"), q_m, pair(P, "q_ref"), dq_l, dq_m
        )
    )


def equilibrium_states(P):
    """The PI-PBC has no state."""
    return []


def state_derivative(P, x_c, y):
    """The PI-PBC of Prop. 1 has no state."""
    return []


def storage(P, x_c, y):
    """H_c = 1/2 ||q_m - q_*||^2_{K_I} [J with k_tau = 1 N m/A]."""
    return 0.5 * sum(k * (qm - qr) ** 2 for k, qm, qr in zip(pair(P, "K_I"), y[2:4], pair(P, "q_ref")))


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
