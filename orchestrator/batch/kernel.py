"""The compiled loop: a schedule (:mod:`orchestrator.batch.schedule`) run for every run of a batch, on the FMUs' own equations.

Every function of the equation modules that the FMUs run (:data:`MODULES`) is
registered with numba (``register_jitable``): the loop calls the very
functions, and numba compiles them as they are. What the loop adds is what
each FMU's glue does around them, call by call:

- the plant (``FlexJointPlant``): a step is :func:`fmus.plant.motion.step`
  with the torques of the commands held, a non-finite command latching
  ``fault``; its outputs are :func:`fmus.plant.flexjoint.outputs`;
- a controller: its measurements are its inputs in the law's order (the
  PI-PBC's velocities measured or estimated, :func:`fmus.controller.pi_pbc.velocities`);
  a step advances its states (:func:`fmus.controller.interface.advance_states`)
  or the PI-PBC's estimator memory; its outputs are the commands, the
  states, H_c and the velocities, as :func:`fmus.controller.interface.outputs`;
- the encoder: its outputs are :func:`fmus.sensor.encoder.outputs`; a step
  latches the start angles and draws the next noise (:mod:`orchestrator.batch.streams`).

A run ends at the first check that fails (as the master's), or at a step
that raises (the FMU would refuse it; the master ends the run there).
"""
import hashlib
import inspect
import math
import sys
from pathlib import Path

import numba
import numpy as np
from numba.extending import register_jitable

import fmus.numerics
from fmus.controller import interface, pi_pbc, sat_int_pbc, sat_pbc, saturation
from fmus.plant import flexjoint, friction, motion
from fmus.sensor import encoder

from . import metrics, streams
from .schedule import CHECK, READ, RECORD, SET, STEP

#: The modules whose functions the loop runs, compiled as they are.
MODULES = (fmus.numerics, flexjoint, friction, motion, saturation, interface, sat_pbc, sat_int_pbc, pi_pbc, encoder,
           metrics, streams)
#: How a run ended: every step done, a check failed, a step raised.
COMPLETED, DIVERGED, FAILED = 0, 1, 2
#: The laws, by their code in the loop (:data:`orchestrator.batch.records.LAWS`).
SAT_PBC, SAT_INT_PBC, PI_PBC = 0, 1, 2
#: The plant's outputs by group: the angles (its state), then the rates; the rest after them.
N_ANGLES, N_MEASURED = len(flexjoint.MEASURED) // 2, len(flexjoint.MEASURED)


def _register():
    for module in MODULES:
        for value in vars(module).values():
            if inspect.isfunction(value) and value.__module__ == module.__name__:
                register_jitable(value)


_register()


@register_jitable
def _plant_read(P, x, i_m, faulted, mode, refs, start, count, slots):
    """The plant's outputs that a read takes, into their slots: as the FMU, only the groups asked for.

    The angles are the state; the rates cost a solve of the mass matrix; the rest (H, tau, F_f,
    stuck, fault) more. A read of the angles alone (what a controller is given) computes nothing.
    """
    highest = 0
    for i in range(0, count, 2):
        highest = max(highest, refs[start + i])
    if highest >= N_MEASURED:
        out = flexjoint.outputs(P, x, (i_m[0], i_m[1]), faulted, (mode[0], mode[1]),
                                flexjoint.motor_torque(P, i_m[0], i_m[1]))
        for i in range(0, count, 2):
            slots[refs[start + i + 1]] = out[refs[start + i]]
    elif highest >= N_ANGLES:
        measured = flexjoint.measured(P, x)
        for i in range(0, count, 2):
            slots[refs[start + i + 1]] = measured[refs[start + i]]
    else:
        for i in range(0, count, 2):
            slots[refs[start + i + 1]] = x[refs[start + i]]


@register_jitable
def _law_outputs(law, L, x_c, y, out):
    """The controller's outputs into ``out``: commands, states, H_c, velocities (the order of the interface)."""
    if law == SAT_PBC:
        u, storage = sat_pbc.control(L, x_c, y), sat_pbc.storage(L, x_c, y)
    elif law == SAT_INT_PBC:
        u, storage = sat_int_pbc.control(L, x_c, y), sat_int_pbc.storage(L, x_c, y)
    else:
        u, storage = pi_pbc.control(L, x_c, y), pi_pbc.storage(L, x_c, y)
    out[0], out[1] = u[0], u[1]
    n = len(x_c)
    for i in range(n):
        out[2 + i] = x_c[i]
    out[2 + n] = storage
    if law == PI_PBC:
        for i in range(4):
            out[3 + n + i] = y[4 + i]
    return 3 + n + (4 if law == PI_PBC else 0)


@register_jitable
def _measurements(law, L, inputs, started, q_prev, h_prev, z_v):
    """The measurements a law uses: its inputs (the PI-PBC: the angles, then the velocities it uses)."""
    q = (inputs[0], inputs[1], inputs[2], inputs[3])
    if law != PI_PBC:
        return q + (0.0, 0.0, 0.0, 0.0)  # the laws read the angles alone
    memory = pi_pbc.Memory(started, (q_prev[0], q_prev[1], q_prev[2], q_prev[3]), h_prev,
                           (z_v[0], z_v[1], z_v[2], z_v[3]))
    return q + pi_pbc.velocities(L, memory, q, (inputs[4], inputs[5], inputs[6], inputs[7]))


@register_jitable
def _failing(values, count, rad, c, fault, limit):
    """True where the master's check of component ``c`` stops the run (see ``orchestrator.cosim.exchange``).

    ``rad`` is indexed in place: a slice of an array shared by the threads would count references to it,
    and the threads would take turns at that count.
    """
    if fault >= 0 and values[fault] != 0.0:
        return True
    for i in range(count):
        if not math.isfinite(values[i]):
            return True
    for i in range(count):
        if rad[c, i] and abs(values[i]) > limit:
            return True
    return False


@register_jitable
def _run(r, ops, refs, floats, n_slots, roles, rad, fault, limits, plant_P, plant_tol, plant_x0, plant_mode0,
         law, law_P, n_states, encoder_P, encoder_words, kept_at, state_at, table, table_row, status, stopped,
         checked, inputs, times, kept, finite):
    """One run of the batch (see :func:`run`): its status and where it stopped, the columns the metrics read.

    ``checked`` and ``inputs`` get the failing check's outputs and the component's inputs; ``finite[0]``
    whether every recorded controller state stayed finite.
    """
    plant_c, controller_c, encoder_c = roles[0], roles[1], roles[2]
    P, tol = plant_P[r], plant_tol[r]
    x, x_new, z = plant_x0[r].copy(), np.empty(8), np.empty(8)
    dense = (np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8))
    mode, h_next, faulted, i_m = plant_mode0[r].copy(), 1e-3, False, np.zeros(2)
    L = law_P[r]
    x_c, x_c_z, x_c_new, c_in = np.zeros(n_states), np.empty(n_states), np.empty(n_states), np.zeros(8)
    started, q_prev, h_prev, z_v = False, np.zeros(4), 0.0, np.zeros(4)
    c_out = np.empty(16)
    E = encoder_P[r]
    e_in, q_start, e_started, noise = np.zeros(4), np.zeros(4), False, np.zeros(4)
    mt, kept_gauss = np.zeros(streams.SIZE, np.uint64), np.zeros(1)
    if encoder_c >= 0:
        streams.seeded(encoder_words[r], mt)
        for i in range(4):
            noise[i] = streams.gauss(mt, kept_gauss)
    slots = np.empty(n_slots)
    row, failed = 0, -1
    for k in range(ops.shape[0]):
        code, c, start, count = ops[k, 0], ops[k, 1], ops[k, 2], ops[k, 3]
        if code == READ:
            if c == plant_c:
                _plant_read(P, x, i_m, faulted, mode, refs, start, count, slots)
            elif c == controller_c:
                y = _measurements(law, L, c_in, started, q_prev, h_prev, z_v)
                _law_outputs(law, L, x_c, y, c_out)
                for i in range(0, count, 2):
                    slots[refs[start + i + 1]] = c_out[refs[start + i]]
            else:
                q = (e_in[0], e_in[1], e_in[2], e_in[3])
                from_ = (q_start[0], q_start[1], q_start[2], q_start[3]) if e_started else q
                out = encoder.outputs(E, q, from_, noise)
                for i in range(0, count, 2):
                    slots[refs[start + i + 1]] = out[refs[start + i]]
        elif code == SET:
            target = i_m if c == plant_c else (c_in if c == controller_c else e_in)
            for i in range(0, count, 2):
                target[refs[start + i]] = slots[refs[start + i + 1]]
        elif code == STEP:
            dt, stopped[r, 0], stopped[r, 1] = floats[k], k, c  # where a step that raises ends the run
            if c == plant_c:
                tau = flexjoint.motor_torque(P, i_m[0], i_m[1])
                faulted = faulted or not flexjoint.commands_finite((i_m[0], i_m[1]))
                x, h_next, x_new = motion.step(P, x, tau, mode, dt, tol, h_next, z, x_new, dense)
            elif c == controller_c:
                y = _measurements(law, L, c_in, started, q_prev, h_prev, z_v)
                if law == SAT_PBC:
                    interface.advance_states(sat_pbc.state_derivative, L, y, x_c, dt, L.observer_method, L.max_step,
                                             x_c_z, x_c_new)
                elif law == SAT_INT_PBC:
                    interface.advance_states(sat_int_pbc.state_derivative, L, y, x_c, dt, L.observer_method,
                                             L.max_step, x_c_z, x_c_new)
                if law != PI_PBC:
                    x_c, x_c_new = x_c_new, x_c
                elif L.velocity_source != "measured":
                    memory = pi_pbc.Memory(started, (q_prev[0], q_prev[1], q_prev[2], q_prev[3]), h_prev,
                                           (z_v[0], z_v[1], z_v[2], z_v[3]))
                    memory = pi_pbc.next_memory(L, memory, (c_in[0], c_in[1], c_in[2], c_in[3]), dt)
                    started, h_prev = memory.started, memory.h_prev
                    for i in range(4):
                        q_prev[i], z_v[i] = memory.q_prev[i], memory.z[i]
            else:
                if not e_started:
                    for i in range(4):
                        q_start[i] = e_in[i]
                e_started = True
                for i in range(4):
                    noise[i] = streams.gauss(mt, kept_gauss)
        elif code == CHECK and failed < 0:  # after one fails, the master makes no other check of the exchange
            for i in range(count):
                checked[i] = slots[refs[start + i]]
            if _failing(checked, count, rad, c, fault[c], limits[c]):
                failed, stopped[r, 0], stopped[r, 1] = k, k, c
                source = i_m if c == plant_c else (c_in if c == controller_c else e_in)
                for i in range(len(source)):
                    inputs[i] = source[i]
        elif code == RECORD:  # after a check that failed, the master still records the row of its grid point
            times[row] = floats[k]
            for i in range(len(kept_at)):
                if kept_at[i] >= 0:
                    kept[i, row] = slots[refs[start + kept_at[i]]]
            for i in range(len(state_at)):
                finite[0] = finite[0] and math.isfinite(slots[refs[start + state_at[i]]])
            if table_row[r] >= 0:
                for i in range(count):
                    table[table_row[r], row, i] = slots[refs[start + i]]
            row += 1
            stopped[r, 2] = row
        if failed >= 0 and (k + 1 == ops.shape[0] or ops[k + 1, 0] != CHECK and ops[k + 1, 0] != RECORD
                            or code == RECORD):
            status[r] = DIVERGED
            return
    status[r] = COMPLETED


def run(ops, refs, floats, n_slots, n_rows, roles, rad, fault, limits, plant_P, plant_tol, plant_x0, plant_mode0,
        law, law_P, n_states, encoder_P, encoder_words, kept_at, state_at, table, table_row, status, values, stopped,
        checked, inputs):
    """Run every run of a batch through one schedule, one after the other.

    A study runs its chunks of runs in parallel, one worker process each (the executor's): a loop
    compiled for threads (numba's ``parallel``) would take twice as long to compile, for nothing.

    Parameters
    ----------
    ops, refs, floats : numpy.ndarray
        The schedule (:class:`orchestrator.batch.schedule.Schedule`).
    n_slots, n_rows : int
        Its storage, and the rows of a run that reaches the stop time.
    roles : numpy.ndarray
        int64: the component index of the plant, the controller and the encoder (-1: none).
    rad, fault, limits : numpy.ndarray
        Per component: which outputs are angles (bool), the index of ``fault`` (-1: none), the limit [rad].
    plant_P, plant_tol, law_P, encoder_P : numba.typed.List
        Per run: the records (:mod:`orchestrator.batch.records`).
    plant_x0, plant_mode0 : numpy.ndarray
        Per run: the plant's initial state and friction mode.
    law : int
        The controller's law (:data:`SAT_PBC`, :data:`SAT_INT_PBC`, :data:`PI_PBC`).
    n_states : int
        Its number of states.
    encoder_words : numba.typed.List
        Per run: the seed words of the encoder's noise (:func:`orchestrator.batch.streams.seed_words`).
    kept_at, state_at : numpy.ndarray
        int64: the position in a row of each column the metrics read (:data:`orchestrator.batch.metrics.KEPT`,
        -1 where not recorded), and of each controller state recorded.
    table : numpy.ndarray
        ``(runs kept, n_rows, columns)``: the rows of the runs whose table is kept.
    table_row : numpy.ndarray
        int64, per run: its index in ``table``, or -1.
    status, values, stopped, checked, inputs : numpy.ndarray
        Out, per run: :data:`COMPLETED`, :data:`DIVERGED` or :data:`FAILED`; the metrics
        (:data:`orchestrator.batch.metrics.NAMES`); the operation and the component it stopped at, and
        the rows recorded; the outputs of the check that failed, and that component's inputs.
    """
    for r in range(len(plant_P)):
        _guarded(r, ops, refs, floats, n_slots, n_rows, roles, rad, fault, limits, plant_P, plant_tol, plant_x0,
                 plant_mode0, law, law_P, n_states, encoder_P, encoder_words, kept_at, state_at, table, table_row,
                 status, values, stopped, checked, inputs)


@register_jitable
def _guarded(r, ops, refs, floats, n_slots, n_rows, roles, rad, fault, limits, plant_P, plant_tol, plant_x0,
             plant_mode0, law, law_P, n_states, encoder_P, encoder_words, kept_at, state_at, table, table_row,
             status, values, stopped, checked, inputs):
    """One run: :func:`_run`, a step that raises ending it as :data:`FAILED`; then its metrics.

    The ``try`` is here, not in the loop over the runs: a loop with more than one way out would not
    run in parallel.
    """
    times, kept, finite = np.empty(n_rows), np.empty((len(kept_at), n_rows)), np.ones(1, np.bool_)
    status[r], stopped[r, 2] = FAILED, 0
    try:
        _run(r, ops, refs, floats, n_slots, roles, rad, fault, limits, plant_P, plant_tol, plant_x0, plant_mode0,
             law, law_P, n_states, encoder_P, encoder_words, kept_at, state_at, table, table_row, status, stopped,
             checked[r], inputs[r], times, kept, finite)
    except Exception:  # noqa: BLE001 - numba passes no exception object: the operation says where it failed
        status[r] = FAILED
    L = law_P[r]
    n = stopped[r, 2]
    if n > 0:
        metrics.compute(times, kept, n, kept_at >= 0, (L.q_ref1, L.q_ref2), status[r] != COMPLETED, finite[0],
                        values[r], np.empty(n))


def sources_digest():
    """The SHA-256 of every source the loop compiles: this module's and those of :data:`MODULES`.

    numba's cache knows a compiled function by its own file alone; the loop is cached under this
    digest instead, so that a change to any equation compiles it anew.

    Returns
    -------
    str
    """
    digest = hashlib.sha256(f"{sys.version}\nnumba {numba.__version__}\n".encode())
    for module in (sys.modules[__name__], *MODULES):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:16]


def _compiled():
    """:func:`run`, compiled and cached in ``<cache>/batch/<sources_digest>`` (:func:`orchestrator.storage.cache_dir`)."""
    from ..storage import cache_dir

    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_dir() / "batch" / sources_digest())
    try:
        return numba.njit(cache=True)(run)
    finally:
        numba.config.CACHE_DIR = before


#: The compiled loop (its docstring and arguments are :func:`run`'s).
compiled = _compiled()
