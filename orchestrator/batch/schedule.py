"""The master's own schedule of a run: what it steps, reads, sets, checks and records, in order, traced.

The batch engine follows the master's semantics exactly by running the
master itself (:func:`orchestrator.cosim.master.walk` over an
:class:`~orchestrator.cosim.exchange.Exchange`) once per system structure, on
instances that compute nothing: each read gives fresh *registers* (names of
values not yet known), which the exchange moves about as it moves values (its
slots, the queues of delayed connections, a timed controller's pending
outputs); each write, step, check and recorded row is logged with the
registers it takes. The result is a straight-line program that the compiled
loop (:mod:`orchestrator.batch.kernel`) runs for every run of a batch with its
own numbers: the same calls, with the same step sizes (the very floats the
master computes), in the same order.

Nothing the master decides depends on the values it exchanges, but for two
things: an input set to the value it had is not set again (so a read after
it is skipped), and a check can end the run. The registers of a trace are all
distinct, so every such set and read is kept: setting an input to its own
value and reading again gives the same values, so this changes nothing. The
checks are logged, and the compiled loop ends a run at the first one that
fails, as the master would.

Registers are then given storage: a register's slot is free again after its
last use (a linear scan), so a run holds a few dozen values, not one per read.
"""
import dataclasses
from pathlib import Path

import numpy as np

from fmus.signals import INPUT_START

from .. import registry
from ..cosim import master, system
from ..cosim.exchange import Exchange
from ..fmu.types import FLOAT64

#: The operations of a schedule: ``(code, component, start, count)`` rows (see :class:`Schedule`).
STEP, READ, SET, CHECK, RECORD = range(5)


@dataclasses.dataclass
class _Variable:
    """A model variable as an FMU's description declares it (what the master reads of it)."""

    name: str
    causality: str
    unit: str
    type: str = "Real"
    declaredType: object = None  # as fmpy's ModelVariable spells it; a model's signals declare no type


class _Traced:
    """A flexcosim model as the master sees an instance of it; every call is logged in ``trace``."""

    def __init__(self, name, model, index, trace):
        self.name, self.index, self.trace = name, index, trace
        self.path = Path(f"{model.name}.fmu")
        self.variables = {s.name: _Variable(s.name, "input", s.unit) for s in model.input_signals}
        self.variables.update({s.name: _Variable(s.name, "output", s.unit) for s in model.output_signals})
        self.kinds = dict.fromkeys(self.variables, FLOAT64)  # a model's signals are all Float64
        self.outputs = [s.name for s in model.output_signals]
        self.inputs = [s.name for s in model.input_signals]

    def start(self, name):
        return INPUT_START

    def names(self, causality, unit=None):
        return [n for n, v in self.variables.items() if v.causality == causality and unit in (None, v.unit)]

    def reader(self, names):
        positions = [self.outputs.index(n) for n in names]
        return lambda: self.trace.read(self.index, positions)

    def writer(self, names):
        positions = [self.inputs.index(n) for n in names]
        return lambda values: self.trace.set(self.index, positions, values)

    def step(self, t, dt):
        self.trace.step(self.index, dt)


class _Trace:
    """The log of one traced run: operations over registers."""

    def __init__(self):
        self.ops, self.refs, self.floats, self.grid, self.registers = [], [], [], [], 0
        self.j, self.now = 0, 0.0  # the master's grid point, and the time of the exchange it is in

    def _op(self, code, component, refs=(), value=0.0):
        start = len(self.refs)
        self.refs.extend(refs)
        self.floats.append(value)
        self.grid.append(self.j)
        self.ops.append((code, component, start, len(refs)))

    def read(self, component, positions):
        fresh = list(range(self.registers, self.registers + len(positions)))
        self.registers += len(positions)
        self._op(READ, component, [x for pair in zip(positions, fresh) for x in pair])
        return fresh

    def set(self, component, positions, registers):
        self._op(SET, component, [x for pair in zip(positions, registers) for x in pair])

    def step(self, component, dt):
        self._op(STEP, component, value=dt)

    def check(self, component, registers):
        self._op(CHECK, component, registers, self.now)

    def record(self, t, registers):
        self._op(RECORD, -1, registers, t)


@dataclasses.dataclass(frozen=True)
class Schedule:
    """A run's schedule: every operation of the master, over the storage slots of the values.

    Attributes
    ----------
    components : tuple of str
        The component names, in the scenario's order; an operation's component is an index into it.
    models : tuple of str
        Each component's registered model.
    ops : numpy.ndarray
        ``(n, 4)`` int64: ``code, component, start, count`` per operation, in order. ``STEP``
        steps the component by ``floats[k]`` seconds; ``READ`` computes its outputs and stores
        output ``refs[start + 2 i]`` in slot ``refs[start + 2 i + 1]``, for i < count / 2;
        ``SET`` sets input ``refs[start + 2 i]`` from slot ``refs[start + 2 i + 1]``; ``CHECK``
        checks the component's outputs held in slots ``refs[start:start + count]`` (in output
        order); ``RECORD`` records a row at time ``floats[k]`` of the slots ``refs[start:start + count]``.
    refs : numpy.ndarray
        int64: the operations' output, input and slot indices.
    floats : numpy.ndarray
        float64, per operation: a step's length [s]; the time of a check's exchange, when a run that fails
        it is diverged [s]; a row's time [s].
    grid : numpy.ndarray
        int64, per operation: the master's grid point j then (a step that raises ends the run at t_j).
    slots : int
        The storage a run needs, in values.
    columns : tuple of str
        The recorded columns (``<component>.<variable>``), in the order of a row.
    rows : int
        The rows a run that reaches ``stop_time`` records.
    exchange : Exchange
        The traced exchange: its checks (:meth:`reason`) name what stops a run, as the master's do.
    info : dict
        What a run's JSON says of the master (:func:`orchestrator.cosim.master.describe`).
    """

    components: tuple
    models: tuple
    ops: np.ndarray
    refs: np.ndarray
    floats: np.ndarray
    grid: np.ndarray
    slots: int
    columns: tuple
    rows: int
    exchange: object = dataclasses.field(repr=False, compare=False)
    info: dict = dataclasses.field(repr=False, compare=False)

    def reason(self, component, outputs, inputs):
        """Why the master stops a run whose ``component`` gives ``outputs`` with ``inputs`` set: its own check's words.

        Parameters
        ----------
        component : int
            An index into :attr:`components`.
        outputs : sequence of float
            The component's outputs, in their order.
        inputs : sequence of float
            Its inputs, in their order (the connected ones are those the check names).

        Returns
        -------
        str
            '' if the check passes.
        """
        name = self.components[component]
        part = self.exchange.parts[name]
        part.last_set = [inputs[part.inst.inputs.index(i)] for i in part.inputs]
        return self.exchange.checks[name](list(outputs))


class _TracedExchange(Exchange):
    """The master's exchange, its checks logged instead of made."""

    def __init__(self, traced_system, scenario, trace):
        super().__init__(traced_system, scenario)
        self.checks, self.trace = self._checks, trace
        index = {name: k for k, name in enumerate(scenario.names)}
        self._checks = {name: (lambda values, k=index[name]: trace.check(k, list(values)) or "")
                        for name in self._checks}

    def exchange(self, j, off, due=(), samplers=(), publishers=()):
        self.trace.j, self.trace.now = self.j, self.t0 + j * self.h + off
        return super().exchange(j, off, due, samplers, publishers)

    def finish(self, J):
        self.trace.j = self.j
        return super().finish(J)


def trace(resolved):
    """The schedule of a resolved scenario whose components are all flexcosim's own models.

    Parameters
    ----------
    resolved : Resolved

    Returns
    -------
    Schedule

    Raises
    ------
    ScenarioError
        The connections do not fit or form an algebraic loop, or ``record`` names a variable
        that is neither an output nor an input (as opening the system and the master would say).
    """
    scenario, log = resolved.scenario, _Trace()
    models = [registry.model(scenario.component(name).fmu) for name in scenario.names]
    instances = {name: _Traced(name, model, k, log) for k, (name, model) in enumerate(zip(scenario.names, models))}
    feed = {name: {o: frozenset(i) for o, i in model.feedthrough.items()}
            for name, model in zip(scenario.names, models)}
    links, order, unconnected = system.connect(resolved, instances, feed)
    traced = system.System(instances, links, feed, order, unconnected)
    ex = _TracedExchange(traced, scenario, log)
    ex.system = traced
    columns, kinds, row_of = ex.recorder(scenario.record)
    ex.initial_exchange()
    master.walk(ex, scenario, lambda t: log.record(t, list(row_of())))
    ops, refs = np.array(log.ops, dtype=np.int64).reshape(-1, 4), np.array(log.refs, dtype=np.int64)
    slots = _allocate(ops, refs, log.registers)
    return Schedule(tuple(scenario.names), tuple(m.name for m in models), ops, refs,
                    np.array(log.floats, dtype=np.float64), np.array(log.grid, dtype=np.int64), slots, tuple(columns),
                    sum(1 for op in log.ops if op[0] == RECORD), ex,
                    master.describe(ex.system, scenario, ex, columns, kinds))


def _register_positions(ops):
    """Per operation: the slice of ``refs`` that holds registers, and its stride (READ and SET: every second)."""
    for code, _, start, count in ops:
        if code in (READ, SET):
            yield start + 1, start + count, 2
        else:
            yield start, start + count, 1


def _allocate(ops, refs, registers):
    """Give every register a storage slot, reused once the register is dead; rewrite ``refs`` in place.

    Returns
    -------
    int
        The number of slots.
    """
    last = np.zeros(registers, dtype=np.int64)  # the last operation that names each register (its read at least)
    spans = list(_register_positions(ops.tolist()))
    for k, (a, b, stride) in enumerate(spans):
        last[refs[a:b:stride]] = k
    slot_of, free, used = np.full(registers, -1, dtype=np.int64), [], 0
    for k, ((code, _, _, _), (a, b, stride)) in enumerate(zip(ops.tolist(), spans)):
        registers_here = refs[a:b:stride].copy()
        if code == READ:  # fresh registers get slots (one never used after its read dies at once)
            for register in registers_here.tolist():
                if free:
                    slot_of[register] = free.pop()
                else:
                    slot_of[register], used = used, used + 1
        refs[a:b:stride] = slot_of[registers_here]
        for register in set(registers_here.tolist()):
            if last[register] == k:
                free.append(slot_of[register])
    return used
