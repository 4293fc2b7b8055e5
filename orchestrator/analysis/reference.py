"""Monolithic closed-loop reference: plant and controller in one scipy ODE.

The right-hand side is assembled from the very functions the FMUs call, so
the reference differs from a co-simulation only by sampling and hold, never
by the equations.
"""
import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from fmus.plant import flexjoint


def measurements(plant_P, x, law):
    """The controller's inputs ``y`` (named by ``law.INPUTS``) from plant state ``x``."""
    values = dict(zip(("q_l1", "q_l2", "q_m1", "q_m2"), x[0:4]))
    values.update(zip(("dq_l1", "dq_l2", "dq_m1", "dq_m2"), flexjoint.velocities(plant_P, x)))
    return [values[name] for name in law.INPUTS]


def closed_loop_rhs(plant_P, law, law_P):
    """``f(t, z)`` for ``z = (plant state, controller state)`` in continuous time."""

    def f(t, z):
        x, x_c = list(z[:8]), list(z[8:])
        y = measurements(plant_P, x, law)
        tau = flexjoint.motor_torque(plant_P, *law.control(law_P, x_c, y))
        return flexjoint.derivatives(plant_P, x, tau) + law.state_derivative(law_P, x_c, y)

    return f


def simulate(law, law_P, plant_P, stop_time, output_step=1e-3, x0=None, rtol=1e-11, atol=1e-12):
    """Simulate the continuous-time closed loop from ``x0`` (default: all zero).

    Returns
    -------
    pandas.DataFrame
        ``time``, the plant state and outputs (``plant.<name>``) and the
        controller states and outputs (``controller.<name>``), sampled every
        ``output_step`` seconds.
    """
    n_c = len(law.STATES)
    z0 = np.zeros(8 + n_c) if x0 is None else np.asarray(x0, dtype=float)
    t = np.linspace(0.0, stop_time, int(round(stop_time / output_step)) + 1)
    sol = solve_ivp(closed_loop_rhs(plant_P, law, law_P), (0.0, stop_time), z0, method="DOP853",
                    t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"reference simulation failed: {sol.message}")
    return trajectory_table(law, law_P, plant_P, sol.t, sol.y.T)


def trajectory_table(law, law_P, plant_P, t, z):
    """Outputs of plant and controller along states ``z`` (rows) at times ``t``."""
    rows = []
    for zk in z:
        x, x_c = list(zk[:8]), list(zk[8:])
        y = measurements(plant_P, x, law)
        u = law.control(law_P, x_c, y)
        tau = flexjoint.motor_torque(plant_P, *u)
        v = flexjoint.velocities(plant_P, x)
        rows.append([*x[:4], *v, flexjoint.hamiltonian(plant_P, x), *tau, *u, *x_c,
                     law.storage(law_P, x_c, y)])
    columns = ([f"plant.{n}" for n in ("q_l1", "q_l2", "q_m1", "q_m2", "dq_l1", "dq_l2", "dq_m1", "dq_m2",
                                        "H", "tau_1", "tau_2")]
               + ["controller.i_m1", "controller.i_m2"]
               + [f"controller.{n}" for n in law.STATES] + ["controller.H_c"])
    table = pd.DataFrame(rows, columns=columns)
    table.insert(0, "time", t)
    return table
