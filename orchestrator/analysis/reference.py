"""Monolithic closed-loop reference: plant and controller in one scipy ODE.

The right-hand side is assembled from the very functions the FMUs call, so
the reference differs from a co-simulation only by sampling and hold, never
by the equations.
"""
import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from fmus.controller import interface
from fmus.plant import flexjoint
from fmus.signals import names

_MEASURED = names(flexjoint.MEASURED)


def measurements(plant_P, x, law):
    """The controller's inputs ``y`` (named by ``law.INPUTS``) from plant state ``x``.

    Parameters
    ----------
    plant_P : PlantParameters
    x : sequence of float
        Plant state (q_l, q_m, p_l, p_m).
    law : module
        A controller law of :mod:`fmus.controller`.

    Returns
    -------
    list of float
    """
    values = dict(zip(_MEASURED, flexjoint.measured(plant_P, x)))
    return [values[name] for name in law.INPUTS]


def closed_loop_rhs(plant_P, law, law_P):
    """``f(t, z)`` for ``z = (plant state, controller state)`` in continuous time.

    The FMUs' own equations, with the amplifier's current limit (nonlinear,
    and not sampled: the controller acts continuously).

    Parameters
    ----------
    plant_P : PlantParameters
        The plant's parameters.
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P : dataclass
        Its parameters (``law.Parameters``).

    Returns
    -------
    callable
        ``f(t, z) -> list of float``, dz/dt for z = (q_l, q_m, p_l, p_m, x_c)
        of length 8 + ``len(law.STATES)``; t [s] is unused (autonomous), as
        :func:`scipy.integrate.solve_ivp` calls it.
    """

    def f(t, z):
        x, x_c = list(z[:8]), list(z[8:])
        y = measurements(plant_P, x, law)
        tau = flexjoint.motor_torque(plant_P, *law.control(law_P, x_c, y))
        return flexjoint.derivatives(plant_P, x, tau) + law.state_derivative(law_P, x_c, y)

    return f


def simulate(law, law_P, plant_P, stop_time, output_step=1e-3, x0=None, rtol=1e-11, atol=1e-12):
    """Simulate the continuous-time closed loop from ``x0`` (default: all zero).

    Integrated with scipy's DOP853 over [0, ``stop_time``].

    Parameters
    ----------
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P : dataclass
        Its parameters (``law.Parameters``).
    plant_P : PlantParameters
        The plant's parameters.
    stop_time : float
        End time [s]; the simulation starts at 0.
    output_step : float
        Output interval [s]; the grid has ``round(stop_time / output_step) + 1``
        evenly spaced points from 0 to ``stop_time``.
    x0 : array_like, optional
        Initial z = (q_l, q_m, p_l, p_m, x_c), 8 + ``len(law.STATES)`` values
        (momenta, not rates); None: all zero.
    rtol, atol : float
        Relative and absolute tolerances of the integrator.

    Returns
    -------
    pandas.DataFrame
        ``time``, the plant state and outputs (``plant.<name>``) and the
        controller states and outputs (``controller.<name>``), sampled every
        ``output_step`` seconds.

    Raises
    ------
    RuntimeError
        The integrator failed (its message is included).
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
    """Outputs of plant and controller along states ``z`` (rows) at times ``t``.

    Parameters
    ----------
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P, plant_P : dataclass
        The law's and the plant's parameters.
    t : array_like
        Times [s].
    z : array_like
        One row per time: plant state then controller state.

    Returns
    -------
    pandas.DataFrame
        ``time``, ``plant.<output>`` and ``controller.<output>`` in the FMUs' order.
    """
    rows = []
    for zk in z:
        x, x_c = list(zk[:8]), list(zk[8:])
        y = measurements(plant_P, x, law)
        c = interface.outputs(law, law_P, x_c, y)
        rows.append([*flexjoint.outputs(plant_P, x, c[:2]), *c])
    columns = ([f"plant.{n}" for n in names(flexjoint.OUTPUTS)]
               + [f"controller.{n}" for n in names(interface.output_signals(law))])
    table = pd.DataFrame(rows, columns=columns)
    table.insert(0, "time", t)
    return table
