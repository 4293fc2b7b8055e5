"""The multi-rate co-simulation master: time grid, sampling, hold, delay, divergence.

With plant step h_p and controller step h_c = N h_p, controller samples are
at t_k = t0 + k h_c and plant steps at t_j = t0 + j h_p (computed from the
integer index, so no time drifts). At each sample t_k:

``gauss-seidel`` (ideal sampler, zero-order hold, no computation delay)
    1. read y(t_k) from the plant and set it on the controller;
    2. read u_k = g(y(t_k), x_c(t_k)) (direct feedthrough);
    3. apply the command of step 5 to the plant for N plant steps;
    4. advance the controller by h_c with y(t_k) held.
``jacobi`` (as libcosim's fixed-step algorithm)
    every FMU reads what the others had before the common step: u_k is read
    *before* y(t_k) is set, so u_k = g(y(t_{k-1}), x_c(t_k)), one sample of
    lag on the feedthrough path; then y(t_k) is set and both step.
``delay_steps = d``
    5. the command applied over [t_k, t_{k+1}) is u_{k-d}; before t_d it is u_0.

The run covers [start_time, stop_time], both absolute times as in FMI. If
it is not a whole number of controller steps, the last controller step is
shortened to end exactly at ``stop_time``. Before the
first sample the master sets the controller inputs from the plant's initial
outputs, and the plant inputs from the controller's resulting outputs.

Divergence (a non-finite plant output, or |q| beyond ``divergence_limit``
for any angle: a plant output whose declared unit is rad) is checked at
every plant step, and a runaway controller (a non-finite output, or a state
in rad beyond ``state_limit``) at every sample. Either stops the run,
which is marked diverged at that time, naming the variable; the rows up to
it are kept.

The table is allocated up front, so a run whose table would exceed
``master.max_result_bytes`` is refused before it starts: a fixed-step run's
size is known, and refusing at once beats running for hours into an
out-of-memory error.

A plant fault (a plant output ``fault`` that is not 0: the plant was given a
non-finite command, and switched that motor off) is checked in the same
places, before divergence, and stops the run the same way, with the reason
``plant.i_m1 = nan: motor off``.

A KeyboardInterrupt that an FMU caught inside one of its calls (it says so
in its log, see :data:`fmus.faults.INTERRUPTED`) is raised again here, so
that Ctrl-C stops a run instead of marking it diverged.
"""
import collections
import math
import time as clock

import numpy as np
import pandas as pd

from fmus import faults

from .instance import FmuError, unit_of
from .results import Results
from .scenario import ScenarioError


def _size(n_bytes):
    """``n_bytes`` in binary units, for messages."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n_bytes < 1024 or unit == "TiB":
            return f"{n_bytes:.4g} {unit}"
        n_bytes /= 1024


def _check_size(scenario, n_rows, n_columns):
    """Raise ScenarioError if the results table would exceed ``scenario.max_result_bytes``."""
    needed = n_rows * n_columns * 8
    if needed > scenario.max_result_bytes:
        raise ScenarioError([f"{scenario.source}: stop_time: the results would take {n_rows} rows x {n_columns} "
                             f"columns x 8 bytes = {_size(needed)}, more than master.max_result_bytes = "
                             f"{_size(scenario.max_result_bytes)}; shorten the run, raise output_interval or "
                             f"raise the limit"])


def run(system, scenario, stop=None):
    """Run the co-simulation of an opened :class:`~orchestrator.system.System`.

    Parameters
    ----------
    system : System
        Initialised plant and controller.
    scenario : Scenario
        Steps, algorithm, delay, stop time, output interval.
    stop : StopRequest, optional
        Looked at before every sample (:func:`orchestrator.cosim.interrupts.deferred`): a stop
        signal ends the run there, with the FMUs between calls.

    Returns
    -------
    Results

    Raises
    ------
    ScenarioError
        The results table would exceed ``scenario.max_result_bytes``.
    FmuError
        The FMUs cannot give or take their initial values (a failure after
        the first step ends the run as diverged instead).
    """
    plant, controller = system.plant, system.controller
    p_out, c_out = plant.names("output"), controller.names("output")
    to_ctrl = [(s, d) for sr, s, dr, d in system.links if sr == "plant"]
    to_plant = [(s, d) for sr, s, dr, d in system.links if sr == "controller"]
    read_plant, read_ctrl = plant.real_reader(p_out), controller.real_reader(c_out)
    y_idx = [p_out.index(s) for s, _ in to_ctrl]
    u_idx = [c_out.index(s) for s, _ in to_plant]
    set_ctrl = controller.real_writer([d for _, d in to_ctrl])
    set_plant = plant.real_writer([d for _, d in to_plant])
    angles = [p_out.index(name) for name in plant.names("output", unit="rad")]
    c_angles = [c_out.index(name) for name in controller.names("output", unit="rad")]  # x_cl, x_cm
    fault = p_out.index("fault") if "fault" in p_out else None
    limit = scenario.divergence_limit

    h_p, N, t0 = scenario.plant.step, scenario.ratio, scenario.start_time
    n_plant = scenario.plant_steps
    M = int(round((scenario.output_interval or h_p) / h_p))
    jacobi = scenario.algorithm == "jacobi"
    shape = (n_plant // M + 1, 1 + len(p_out) + len(c_out))
    _check_size(scenario, *shape)
    rows = np.full(shape, np.nan)
    n_rows = 0
    history = collections.deque()
    diverged_at, reason = None, ""

    def check(y, applied):
        if fault is not None and y[fault] != 0.0:
            off = [f"plant.{d} = {v}" for (_, d), v in zip(to_plant, applied) if not math.isfinite(v)]
            return f"{', '.join(off)}: motor off" if off else f"plant.fault = {y[fault]:g}"
        for i, v in enumerate(y):
            if not math.isfinite(v):
                return f"plant.{p_out[i]} = {v}"
        for i in angles:
            if abs(y[i]) > limit:
                return f"|plant.{p_out[i]}| = {abs(y[i]):.6g} rad > {limit:g} rad"
        return ""

    def check_controller(c):  # at each sample: a controller whose states blow up is not a result
        for i, v in enumerate(c):
            if not math.isfinite(v):
                return f"controller.{c_out[i]} = {v}"
        for i in c_angles:
            if abs(c[i]) > scenario.state_limit:
                return f"|controller.{c_out[i]}| = {abs(c[i]):.6g} rad > master.state_limit = {scenario.state_limit:g} rad"
        return ""

    y = read_plant()
    set_ctrl([y[i] for i in y_idx])  # initial propagation, plant -> controller -> plant
    c = read_ctrl()
    set_plant([c[i] for i in u_idx])
    started = clock.perf_counter()
    j = 0  # plant step index: t_j = t0 + j h_p
    try:
        for k in range(n_plant + 1):
            if stop:
                stop.raise_if_set()
            t_k = t0 + j * h_p
            y = read_plant()
            if jacobi:  # the controller's output before it sees y(t_k)
                c = read_ctrl()
                set_ctrl([y[i] for i in y_idx])
            else:
                set_ctrl([y[i] for i in y_idx])
                c = read_ctrl()
            u = [c[i] for i in u_idx]
            if k == 0:
                u_first = u
            history.append(u)
            applied = history.popleft() if len(history) > scenario.delay_steps else u_first
            set_plant(applied)
            y = read_plant()  # the plant's feedthrough outputs (tau) now reflect the applied command
            for pos, i in enumerate(u_idx):
                c[i] = applied[pos]
            n = min(N, n_plant - j)
            for step in range(max(n, 1)):
                if step:
                    y = read_plant()
                t = t0 + (j + step) * h_p
                if (j + step) % M == 0:
                    rows[n_rows] = [t, *y, *c]
                    n_rows += 1
                reason = check(y, applied) or (not step and check_controller(c))
                if reason:
                    diverged_at = t
                    break
                if n:
                    plant.step(t, h_p)
            if reason or not n:
                break
            controller.step(t_k, n * h_p)
            j += n
    except FmuError as error:
        if _interrupted(plant, controller):
            raise KeyboardInterrupt(str(error)) from None
        diverged_at = t0 + j * h_p
        reason = str(error)
    wall = clock.perf_counter() - started
    table = pd.DataFrame(rows[:n_rows], columns=["time"] + [f"plant.{n}" for n in p_out]
                         + [f"controller.{n}" for n in c_out])
    units = {"time": "s"}
    for role, inst, names in (("plant", plant, p_out), ("controller", controller, c_out)):
        units.update({f"{role}.{n}": unit_of(inst.variables[n]) for n in names})
    table.attrs["units"] = units
    info = dict(scenario=scenario.name, algorithm=scenario.algorithm, delay_steps=scenario.delay_steps,
                plant_step=h_p, controller_step=scenario.controller.step, stop_time=scenario.stop_time,
                units=units)
    return Results(scenario.name, table, diverged_at is not None, diverged_at, reason, wall, info)


def _interrupted(*instances):
    """True if an FMU's last log message says that a KeyboardInterrupt cut one of its calls short.

    pythonfmu may deliver a message to the logger of another instance than its own, so every
    instance's last message is read.
    """
    return any(faults.INTERRUPTED in m for inst in instances for m in inst.messages[-1:])
