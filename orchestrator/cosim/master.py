"""The multi-rate co-simulation master for any number of FMUs: time grid, exchange, delays, timing.

Time grid. h is the smallest component step; component c steps n_c h
(an integer). Every time is computed from integer indices, t_j = t0 + j h,
so nothing drifts. Component c communicates at t_j for j a multiple of n_c,
and every component communicates at ``stop_time`` (a last step that does
not fit is shortened). A component is stepped to a communication point just
before it communicates there, over the whole interval since its last one.

Exchange at a communication point t (the components that communicate there):

``gauss-seidel``
    component by component in the order of :mod:`orchestrator.cosim.graph` (a
    source whose output depends directly on its inputs comes before the
    components it feeds), its inputs are set from the values its sources give
    now, and its outputs are read. A component that feeds one before it in the
    order is first read for what it gives its connections (off the grid, where
    it was just stepped, whole). So a direct-feedthrough output reaches its
    targets at the same t; the scenario's order of components does not matter.
``jacobi`` (as libcosim's fixed-step algorithm)
    each component's outputs are read, then every input is set from these
    values: what every FMU had before the exchange. A direct-feedthrough
    path gains one step of lag per component on it.
``delay_steps = d`` on a connection
    the target gets the value the source gave d of the source's
    communication points ago; before that, the value of the initial exchange.
    (``master.delay_steps`` is the delay of the connections from ``controller``.)

Before t0's exchange, an initial exchange in the Gauss-Seidel order gives
every input a value. The values exchanged are the only values recorded: a
row at time t holds each output as its component last gave it (at its
latest communication point <= t), and each recorded input as last set; each
column has its variable's type (:mod:`orchestrator.cosim.columns`).

Timing of a real digital controller, ``[<component>.timing]`` (see
:class:`orchestrator.cosim.schema.Timing`): with h_c its step and t_k its
k-th nominal sampling instant,

- its sample k is taken at s_k = t_k + e_k h_c, e_k uniform in [0, J)
  (jitter; e_k = 0 without it): its inputs are set from what its sources
  give at s_k, its outputs read, and it steps from t_k over h_c, by its own
  clock (it does not know its jitter);
- what it outputs takes effect at a_k = s_k + d h_c (computation delay);
  until then its targets keep the previous values;
- with probability p the sample is dropped: no inputs, no outputs, no step;
  its targets keep the previous values, and its next step covers both
  periods.
Every component upstream of it (its sources, and theirs through outputs that
depend directly on inputs) is stepped to s_k and exchanges there, and every
component downstream to a_k: their steps are split at these instants (the
plant FMU accepts variable steps), whatever their own steps are (an encoder
slower than the controller is then read at every sample). These extra
exchanges do not count as steps of delayed connections: a connection with
``delay_steps = d`` still gives what its source gave at its own d-th last
communication point. A timed component samples at its instants t_k before
``stop_time`` only (a sample at the stop time could not take effect), and is
stepped to the stop time at the end. The e_k and the drops are drawn once per
run, from two generators ``numpy.random.default_rng`` spawned by
``numpy.random.SeedSequence(seed).spawn(2)`` (the first for e_k, the second
for the drops, so that changing p leaves the instants as they were); the
instants and the dropped samples are recorded in the results. With every
timing at zero nothing of this happens: the component exchanges on the grid
like any other.

Divergence (a non-finite float output, |y| beyond ``divergence_limit`` for an
output whose declared unit is rad, beyond ``state_limit`` for the
``controller``'s) and faults (an output ``fault`` that is not 0: the plant
was given a non-finite command and switched that motor off) are checked
each time a component gives its outputs. Either stops the run, which is
marked diverged at that time, naming the variable; the rows up to it are
kept. The table is allocated up front, so a run whose table would exceed
``master.max_result_bytes`` is refused before it starts.

A KeyboardInterrupt that an FMU caught inside one of its calls (it says so
in its log, see :data:`fmus.faults.INTERRUPTED`) is raised again here, so
that Ctrl-C stops a run instead of marking it diverged.
"""
import time as clock

import numpy as np
import pandas as pd

from fmus import faults

from . import columns as typed
from .exchange import Exchange
from ..fmu.description import unit_of
from .instance import FmuError
from .results import Results
from ..errors import ScenarioError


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
    """Run the co-simulation of an opened :class:`~orchestrator.cosim.system.System`.

    Parameters
    ----------
    system : System
        Initialised, connected instances.
    scenario : Scenario
        Steps, algorithm, timing, stop time, output interval, what to record.
    stop : StopRequest, optional
        Looked at before every communication point (:func:`orchestrator.cosim.interrupts.deferred`):
        a stop signal ends the run there, with the FMUs between calls.

    Returns
    -------
    Results

    Raises
    ------
    ScenarioError
        The results table would exceed ``scenario.max_result_bytes``, or ``record`` names a
        variable that is neither an output nor an input.
    FmuError
        The FMUs cannot give or take their initial values (a failure after
        the first step ends the run as diverged instead).
    """
    ex = Exchange(system, scenario)
    h, t0, J = scenario.base_step, scenario.start_time, scenario.base_steps
    columns, kinds, row_of = ex.recorder(scenario.record)
    shape = (J // _every(scenario) + 1, 1 + len(columns))
    _check_size(scenario, *shape)
    # all Float64: one float array, as fast as ever; any other kind: a column of its own dtype
    rows, store = (np.full(shape, np.nan), None) if typed.all_float64(kinds) else \
        (None, typed.TypedRows(shape[0], kinds))
    n_rows = 0

    def record(t):
        nonlocal n_rows
        if store is None:
            rows[n_rows, 0] = t
            rows[n_rows, 1:] = row_of()
        else:
            store.add(n_rows, t, row_of())
        n_rows += 1

    ex.initial_exchange()
    started = clock.perf_counter()
    try:
        diverged_at, reason = walk(ex, scenario, record, stop)
    except FmuError as error:
        if _interrupted(system.instances.values()):
            raise KeyboardInterrupt(str(error)) from None
        diverged_at, reason = t0 + ex.j * h, str(error)
    wall = clock.perf_counter() - started
    table = pd.DataFrame(rows[:n_rows], columns=["time"] + columns) if store is None else \
        store.frame(n_rows, columns)
    info = describe(system, scenario, ex, columns, kinds)
    table.attrs["units"], table.attrs["types"] = info["units"], info["types"]
    return Results(scenario.name, table, diverged_at is not None, diverged_at, reason, wall, info)


def describe(system, scenario, ex, columns, kinds):
    """What a run's JSON says of the master: its settings, the system, the timing, the recorded columns' units.

    Parameters
    ----------
    system : System
        The run's system (its instances' variables give the units).
    scenario : Scenario
    ex : Exchange
        The run's exchange (its timing record).
    columns : list of str
        The recorded columns, ``<component>.<variable>``.
    kinds : list
        Their FMI types, as :meth:`~orchestrator.cosim.exchange.Exchange.recorder` gives them.

    Returns
    -------
    dict
        ``scenario``, ``algorithm``, ``delay_steps``, ``base_step``, ``stop_time``, ``units`` (column ->
        unit, ``time`` included), ``types``, ``components``, ``connections``, ``order``,
        ``unconnected_inputs``, ``timing``, and the ``plant_step`` and ``controller_step`` where the
        system has these components.
    """
    units = {"time": "s"}
    for column in columns:
        name, variable = column.split(".", 1)
        units[column] = unit_of(system.instances[name].variables[variable])
    info = dict(scenario=scenario.name, algorithm=scenario.algorithm, delay_steps=scenario.delay_steps,
                base_step=scenario.base_step, stop_time=scenario.stop_time, units=units,
                types=typed.types_of(columns, kinds),
                components={n: dict(fmu=c.fmu, step=c.step) for n, c in scenario.components},
                connections=[str(link) for link in system.links], order=list(system.order),
                unconnected_inputs=system.unconnected, timing=ex.timing_record())
    for role in ("plant", "controller"):
        if role in scenario.names:
            info[f"{role}_step"] = scenario.component(role).step
    return info


def _every(scenario):
    """The base steps between two rows of the table: ``output_interval`` (default: the base step)."""
    h = scenario.base_step
    return int(round((scenario.output_interval or h) / h))


def walk(ex, scenario, record, stop=None):
    """The time grid: every exchange of a run from t0 on, after its initial exchange; a row recorded at each output instant.

    Parameters
    ----------
    ex : Exchange
        The run's exchange, after :meth:`~orchestrator.cosim.exchange.Exchange.initial_exchange`;
        ``ex.j`` tells the grid point it is at.
    scenario : Scenario
    record : callable
        ``record(t)``: a row at time t, after the exchange at t (every ``output_interval``).
    stop : StopRequest, optional
        Looked at before every communication point.

    Returns
    -------
    diverged_at : float or None
        When a check stopped the run (None: it reached ``stop_time``).
    reason : str
        Why ('' if it did not stop).
    """
    h, t0, J, M = scenario.base_step, scenario.start_time, scenario.base_steps, _every(scenario)
    for j in range(J + 1):
        ex.j = j
        for off, samplers, publishers in ex.events_before(j):  # off-grid instants in (t_{j-1}, t_j)
            if stop:
                stop.raise_if_set()
            reason = ex.exchange(j - 1, off, samplers=samplers, publishers=publishers)
            if reason:
                return t0 + (j - 1) * h + off, reason
        if stop:
            stop.raise_if_set()
        samplers, publishers = ex.events_at(j)
        reason = ex.exchange(j, 0.0, due=ex.due(j, J), samplers=samplers, publishers=publishers)
        t = t0 + j * h
        if j % M == 0:
            record(t)
        if reason:
            return t, reason
    ex.finish(J)
    return None, ""


def _interrupted(instances):
    """True if an FMU's last log message says that a KeyboardInterrupt cut one of its calls short.

    Every instance's last message is read. (Each message reaches its own instance now, see
    :mod:`orchestrator.cosim.instance`; before, fmpy's logging proxy gave them all to the instance
    created last.)
    """
    return any(faults.INTERRUPTED in m for inst in instances for m in inst.messages[-1:])
