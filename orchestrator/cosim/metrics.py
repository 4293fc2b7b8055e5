"""Metrics of one run, computed from its results table.

=====================  ==============================================================  =====
metric                 definition                                                      unit
=====================  ==============================================================  =====
final_error_l<i>       q_l_i(T) - q*_i                                                 rad
overshoot_l<i>         largest excursion past q*_i, in % of the step |q*_i - q_l_i(0)| %
settling_time_l<i>     first time after which |q_l_i - q*_i| stays within 2 % of the   s
                       step (NaN: not settled by the end of the run)
iae_l<i>               integral of |q_l_i - q*_i| dt (trapezoidal)                     rad.s
max_abs_i_m<i>         max |i_m_i| of the controller's command                         A
tv_i_m<i>              total variation sum |i_m_i(t_{j+1}) - i_m_i(t_j)| (chattering)  A
chatter_i_m<i>         tv of i_m_i over the last CHATTER_WINDOW (5 s; the whole run if  A/s
                       shorter), per second: what is left of the motion at the end
h_zeta_max_increase    largest rise max_{t2 >= t1} (S(t2) - S(t1)) of S = H + H_c:     J
                       a passivity violation caused by sampling (0 when S never rises)
activity_ratio         tv of i_m over the second half of the run / tv over the first   1
converging             not diverged, finite controller states, and activity_ratio <    bool
                       CONVERGING_RATIO (or no activity left): the loop's motion is
                       dying out
diverged               the run stopped on a non-finite or runaway plant output         bool
=====================  ==============================================================  =====

A metric whose columns the scenario does not record (``record``) is left out;
without the commands, ``activity_ratio`` and ``converging`` are None (unknown).

Why ``activity_ratio``: from the paper's initial state, joint 1 needs far more
than 20 s to reach q* (C1's slowest mode is -0.043/s), so the distance to q*
after 20 s cannot tell a stable loop from an unstable one. The command's
activity can: in the step study every loop that the sampled-data analysis
calls stable has a ratio of at most 0.55, and every unstable one at least
0.97 (the saturated command keeps chattering or oscillating).
"""
import math

import numpy as np

from fmus.signals import ANGLES, COMMANDS as _COMMANDS

COMMANDS = tuple(f"controller.{s.name}" for s in _COMMANDS)
LINKS = tuple(f"plant.{s.name}" for s in ANGLES[:2])
CONVERGING_RATIO = 0.75  # a run converges when its activity_ratio is below this
CHATTER_WINDOW = 5.0  # [s] at the end of a run, over which chatter_i_m<i> is taken
#: The unit of each metric, by the start of its name (the table above).
_UNITS = (("final_error_", "rad"), ("overshoot_", "%"), ("settling_time_", "s"), ("iae_", "rad.s"),
          ("max_abs_i_m", "A"), ("tv_i_m", "A"), ("chatter_i_m", "A/s"), ("h_zeta_max_increase", "J"),
          ("activity_ratio", "1"))


def unit(metric):
    """The unit of a metric (the module's table), '' for one without (``converging``, ``diverged``).

    Parameters
    ----------
    metric : str

    Returns
    -------
    str
    """
    return next((u for prefix, u in _UNITS if metric.startswith(prefix)), "")


def _tv(frame):
    return float(sum(np.abs(np.diff(frame[c].to_numpy())).sum() for c in COMMANDS if c in frame))


def largest_rise(values):
    """The largest rise of a sequence: max over t2 >= t1 of values[t2] - values[t1].

    Parameters
    ----------
    values : array_like
        A sequence in time order, e.g. H + H_c [J].

    Returns
    -------
    float
        0 for a non-increasing (or empty) sequence.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return 0.0
    return float(np.max(values - np.minimum.accumulate(values)))


def settling_time(t, error, band):
    """The first time after which |error| stays within ``band``.

    Parameters
    ----------
    t : numpy.ndarray
        Times [s].
    error : numpy.ndarray
        The error at those times, e.g. q_l - q_* [rad].
    band : float
        Half-width of the band, in the unit of ``error``.

    Returns
    -------
    float
        That time [s]; NaN if the last sample is outside the band (not settled).
    """
    outside = np.flatnonzero(np.abs(error) > band)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return math.nan
    return float(t[outside[-1] + 1])


def compute(results, q_ref, model=None):
    """The metrics of one run.

    Parameters
    ----------
    results : Results
        A run's table and status.
    q_ref : sequence of float or None
        The set point q* [rad]; None leaves out the link metrics.
    model : registry.Model, optional
        The controller's registered model: its states are checked for
        finiteness (a foreign controller's states are unknown).

    Returns
    -------
    dict
        The metrics of the table above, by name.
    """
    table = results.table
    t = table["time"].to_numpy()
    out = {}
    for i, (target, column) in enumerate(zip(q_ref or (), LINKS), start=1):
        if column not in table:  # not recorded (``record``), or no plant of flexcosim's
            continue
        q = table[column].to_numpy()
        error = q - target
        step = abs(target - q[0]) or 1.0
        direction = math.copysign(1.0, target - q[0])
        out[f"final_error_l{i}"] = float(error[-1])
        out[f"overshoot_l{i}"] = float(max(0.0, np.max(error * direction)) / step * 100.0)
        out[f"settling_time_l{i}"] = settling_time(t, error, 0.02 * step)
        out[f"iae_l{i}"] = float(np.trapezoid(np.abs(error), t)) if len(t) > 1 else 0.0
    for i, column in enumerate(COMMANDS, start=1):
        if column not in table:
            continue
        u = table[column].to_numpy()
        out[f"max_abs_i_m{i}"] = float(np.max(np.abs(u)))
        out[f"tv_i_m{i}"] = float(np.abs(np.diff(u)).sum())
        last = t >= t[-1] - CHATTER_WINDOW
        window = t[-1] - t[last][0]
        out[f"chatter_i_m{i}"] = float(np.abs(np.diff(u[last])).sum() / window) if window > 0 else 0.0
    if "controller.H_c" in table and "plant.H" in table:
        out["h_zeta_max_increase"] = largest_rise((table["plant.H"] + table["controller.H_c"]).to_numpy())
    states = [f"controller.{name}" for name in (model.states if model else ()) if f"controller.{name}" in table]
    finite = bool(np.isfinite(table[states].to_numpy()).all()) if states else True
    if any(c in table for c in COMMANDS):
        middle = 0.5 * (t[0] + t[-1])
        second, first = _tv(table[t >= middle]), _tv(table[t <= middle])
        out["activity_ratio"] = second / first if first > 0 else (0.0 if second == 0 else math.inf)
        dying_out = out["activity_ratio"] < CONVERGING_RATIO or second < 1e-9
        out["converging"] = bool(not results.diverged and finite and dying_out)
    else:  # the commands are not recorded: whether the loop settles is unknown, not True
        out["activity_ratio"] = out["converging"] = None
    out["diverged"] = bool(results.diverged)
    out["diverged_at"] = results.diverged_at
    return out
