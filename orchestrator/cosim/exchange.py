"""What the master does at one communication point: step, read, set, delay, sample, check.

:mod:`orchestrator.cosim.master` defines the semantics and walks the time
grid; :class:`Exchange` keeps the values that cross between the
components and carries out one exchange at a time. Every output of every
component has one slot in a flat list (``values``): a component's read
writes its slots, a target's inputs are gathered from them, or from the
queue of a connection with a delay.

A value keeps the Python type of its variable's kind (float, int, bool, str,
bytes; :mod:`orchestrator.fmu.types`); a connection with ``convert = true``
converts it as the target's input is set, so the slots and the inputs as
last set hold what the sources gave.
"""
import collections
import math

import numpy as np

from ..fmu.description import unit_of
from ..fmu.types import converter
from ..errors import ScenarioError


class _Everything:
    """A set that holds every object (the members are all at their own points)."""

    def __contains__(self, item):
        return True


_ALL = _Everything()


class _Part:
    """One component in the loop: its instance, its slots, its sources, its clock."""

    def __init__(self, name, inst, n, lo, inputs, conversions):
        self.name, self.inst, self.n = name, inst, n
        self.outputs = inst.names("output")
        self.inputs = inputs  # the connected ones (an input the model does not read may stay unconnected)
        self.lo, self.hi = lo, lo + len(self.outputs)
        self.read = inst.reader(self.outputs)
        self.write = _converting(inst.writer(self.inputs), conversions) if self.inputs else None
        self.sources = []  # per input: (slot, queue or None)
        self.delayed = []  # outgoing delayed connections: (slot, queue, delay)
        self.last_set = None
        self.at = (0, 0.0)  # its FMI time: (base index, offset [s])
        self.pre_read = False
        self.linked = []  # the slots of its outputs that feed a connection, read alone by a pre-read
        self.read_linked = None
        self.timing = None
        self.pending = None


class Exchange:
    """The exchange state of an opened system, for :func:`orchestrator.cosim.master.run`."""

    def __init__(self, system, scenario):
        self.h, self.t0, self.jacobi = scenario.base_step, scenario.start_time, scenario.algorithm == "jacobi"
        self.j = 0  # the grid point the master is at (see orchestrator.cosim.master.walk)
        self.source = scenario.source
        self.values, self.slot, self.parts = [], {}, {}
        by_target = {(link.target, link.input): link for link in system.links}
        for name in scenario.names:
            inst = system.instance(name)
            inputs = [i for i in inst.names("input") if (name, i) in by_target]
            conversions = [_conversion(system, by_target[(name, i)]) for i in inputs]
            part = _Part(name, inst, scenario.multiple(name), len(self.values), inputs, conversions)
            self.values += [math.nan] * len(part.outputs)
            self.slot.update({(name, o): part.lo + i for i, o in enumerate(part.outputs)})
            self.parts[name] = part
        self.order = [self.parts[n] for n in system.order]
        self.links = system.links
        for part in self.parts.values():
            part.sources = [[self.slot[(by_target[(part.name, i)].source, by_target[(part.name, i)].output)], None]
                            for i in part.inputs]
        position = {p.name: k for k, p in enumerate(self.order)}
        for link in system.links:  # read before the exchange if a target comes first in the order
            if position[link.target] < position[link.source]:
                self.parts[link.source].pre_read = True
        sources = {(link.source, link.output) for link in system.links}
        for part in (p for p in self.parts.values() if p.pre_read):
            linked = [o for o in part.outputs if (part.name, o) in sources]
            part.linked = [self.slot[(part.name, o)] for o in linked]
            part.read_linked = part.inst.reader(linked)
        self._checks = {p.name: _checker(p, scenario) for p in self.parts.values()}
        self._timed = [p for p in self.parts.values() if not scenario.component(p.name).timing.ideal]
        self.untimed = [p for p in self.parts.values() if p not in self._timed]
        self._events = {}
        self._timing = {}
        for part in self._timed:
            self._schedule(part, scenario)
        self._feed = system.feedthrough
        self._up = {p.name: self._reach(p, upstream=True) for p in self._timed}
        self._down = {p.name: self._reach(p, upstream=False) for p in self._timed}
        self._between = collections.defaultdict(list)  # j -> [(offset, samplers, publishers)] in (t_j, t_j+1)
        for (i, off), (taking, giving) in self._events.items():
            if off > 0.0:
                self._between[i].append((off, taking, giving))
        for events in self._between.values():
            events.sort(key=lambda item: item[0])

    # --- the grid and the events of the timed components
    def _schedule(self, part, scenario):
        """Draw the sampling instants and the drops of a timed component; index its events."""
        timing = scenario.component(part.name).timing
        part.timing = timing
        h_c, J = part.n * self.h, scenario.base_steps
        count = (J - 1) // part.n + 1  # samples k with t_k < stop_time
        jitter_rng, drop_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(timing.seed).spawn(2))
        offsets = jitter_rng.uniform(0.0, timing.jitter, count) if timing.jitter else np.zeros(count)
        dropped = drop_rng.random(count) < timing.drop_probability
        record = dict(computation_delay=timing.computation_delay, jitter=timing.jitter,
                      drop_probability=timing.drop_probability, seed=timing.seed,
                      sample_times=[], actuation_times=[], dropped=[])
        end = self.t0 + J * self.h
        for k in range(count):
            j_k = k * part.n
            sample = self._instant(j_k, float(offsets[k]) * h_c)
            act = self._instant(j_k, (float(offsets[k]) + timing.computation_delay) * h_c)
            if self._time(*sample) > end:
                break
            record["sample_times"].append(self._time(*sample))
            if dropped[k]:
                record["dropped"].append(k)
                continue
            self._events.setdefault(sample, ([], []))[0].append((part, k))
            if self._time(*act) <= end:
                record["actuation_times"].append(self._time(*act))
                self._events.setdefault(act, ([], []))[1].append(part)
        self._timing[part.name] = record

    def _instant(self, j, offset):
        """(base index, offset in [0, h)) of the time t_j + offset."""
        m = math.floor(offset / self.h)
        return j + m, offset - m * self.h

    def _time(self, j, off):
        return self.t0 + j * self.h + off

    def _reach(self, part, upstream):
        """The components that a timed one exchanges with at its off-grid instants (see the master)."""
        found, todo = [], [part.name]
        while todo:
            name = todo.pop()
            for link in self.links:
                near, far = (link.target, link.source) if upstream else (link.source, link.target)
                if near != name or far in found or self.parts[far] in self._timed:
                    continue
                found.append(far)
                passes = self._feed[link.source][link.output] if upstream else any(
                    self._feed[far][lk.output] for lk in self.links if lk.source == far)
                if passes:
                    todo.append(far)
        return [p for p in self.order if p.name in found]

    def due(self, j, J):
        """The components without timing that communicate at t_j (every one at the stop time)."""
        return [p for p in self.untimed if j % p.n == 0 or j == J]

    def events_at(self, j):
        """(samplers, publishers) of the timed components at the grid point t_j."""
        return self._events.get((j, 0.0), ((), ()))

    def events_before(self, j):
        """[(offset, samplers, publishers)] of the instants strictly between t_{j-1} and t_j."""
        return self._between.get(j - 1, ()) if self._timed else ()

    # --- one exchange
    def _bring(self, part, j, off):
        """Step ``part`` from its time to t_j + off (a whole number of base steps where both are on the grid)."""
        at_j, at_off = part.at
        if (at_j, at_off) != (j, off):
            part.inst.step(self.t0 + at_j * self.h + at_off, (j - at_j) * self.h + (off - at_off))
            part.at = (j, off)

    def _read(self, part, own=True):
        """Read ``part``'s outputs into their slots.

        ``own``: at one of its own communication points, where the newest entry of each delayed
        connection from it takes the value too; an exchange off its grid (split at a timed
        component's instant) leaves the delayed connections as they are.
        """
        out = part.read()
        self.values[part.lo:part.hi] = out
        if own:
            for slot, queue, _ in part.delayed:
                queue[-1] = self.values[slot]
        return out

    def _pre_read(self, part, own):
        """Read what ``part`` gives its connections (it is read whole after its inputs are set; see :meth:`exchange`)."""
        values = self.values
        for slot, value in zip(part.linked, part.read_linked()):
            values[slot] = value
        if own:
            for slot, queue, _ in part.delayed:
                queue[-1] = values[slot]

    def _begin(self, part):
        """A new communication point of ``part``: each delayed connection from it moves on by one."""
        for _, queue, delay in part.delayed:
            queue.append(queue[-1])
            if len(queue) > delay + 1:
                queue.popleft()

    def _set(self, part, force=False):
        """Set the inputs of ``part`` from its sources; True if they changed."""
        if part.write is None:
            return False
        values = self.values
        now = [values[slot] if queue is None else queue[0] for slot, queue in part.sources]
        if force or now != part.last_set:
            part.write(now)
            part.last_set = now
            return True
        return False

    def _publish(self, part):
        self._begin(part)
        self.values[part.lo:part.hi] = part.pending
        for slot, queue, _ in part.delayed:
            queue[-1] = self.values[slot]

    def initial_exchange(self):
        """Before t0: read every component, then set and read them in the Gauss-Seidel order.

        The connections with a delay start from these values.
        """
        for part in self.parts.values():
            self._read(part)
        for part in self.order:
            self._set(part, force=True)
            self._read(part)
            part.pending = self.values[part.lo:part.hi]
        queues = {}
        for part in self.parts.values():
            for k, (slot, _) in enumerate(part.sources):
                link = self._link_to(part.name, part.inputs[k])
                if link.delay:
                    key = (slot, link.delay)
                    if key not in queues:
                        queues[key] = collections.deque([self.values[slot]])
                        self.parts[link.source].delayed.append((slot, queues[key], link.delay))
                    part.sources[k][1] = queues[key]

    def _link_to(self, target, variable):
        """The connection that feeds ``target.variable``."""
        return next(link for link in self.links if (link.target, link.input) == (target, variable))

    def exchange(self, j, off, due=(), samplers=(), publishers=()):
        """One communication point t_j + off; returns why the run must stop there, or ''.

        ``due``: the components on their grid here; ``samplers``: (timed component, k) taking
        sample k here; ``publishers``: timed components whose outputs take effect here.
        """
        members = due
        if samplers or publishers:
            members = list(due)
            for part in [s for s, _ in samplers] + list(publishers):
                near = self._up[part.name] if any(part is s for s, _ in samplers) else []
                if part in publishers:
                    near = near + self._down[part.name]
                members += [p for p in near if p not in members]
        for part in members:
            self._bring(part, j, off)
        for part in due:
            self._begin(part)
        for part in publishers:
            self._publish(part)
        for part, k in samplers:
            self._bring(part, k * part.n, 0.0)
        fresh = off != 0.0  # off the grid, every member is read first (it was just stepped there)
        # the members at one of their own communication points: all of them on the grid without events
        own = {id(p) for p in due} if members is not due else _ALL
        if self.jacobi:  # every input from what the components gave before this exchange
            for part in members:
                self._read(part, id(part) in own)
            for part, _ in samplers:
                part.pending = part.read()
                if not part.timing.computation_delay:  # in effect at once: before the inputs are set
                    self._publish(part)
            for part in members:
                self._set(part)
            for part, _ in samplers:
                self._set(part, force=True)
        else:
            # a component that feeds one before it in the order is read first: off the grid whole (it
            # was just stepped there), on it only what it gives its connections, and whole once its
            # inputs are set (its other outputs are not computed twice)
            for part in members:
                if fresh:
                    self._read(part, id(part) in own)
                elif part.pre_read:
                    self._pre_read(part, id(part) in own)
            taking = {s.name for s, _ in samplers}
            for part in self.order if samplers else members if len(members) < 2 else self.order:
                if part.name in taking:
                    self._set(part, force=True)
                    part.pending = part.read()
                    if not part.timing.computation_delay:
                        self._publish(part)
                elif part in members and (self._set(part) or not fresh):
                    self._read(part, id(part) in own)
        if members is due:  # due keeps the order of the scenario, so the first problem named is stable
            for part in due:
                reason = self._checks[part.name](self.values[part.lo:part.hi])
                if reason:
                    return reason
            return ""
        for part in self.parts.values():  # the order of the scenario, as above
            if part in members:
                reason = self._checks[part.name](self.values[part.lo:part.hi])
            elif any(part is s for s, _ in samplers):
                reason = self._checks[part.name](part.pending)
            else:
                continue
            if reason:
                return reason
        return ""

    def finish(self, J):
        """Step every component to the stop time (the timed ones from their last sample)."""
        for part in self.parts.values():
            self._bring(part, J, 0.0)

    # --- what is recorded
    def recorder(self, record):
        """(columns, kinds, row) for ``record`` (None: every output): ``row()`` gives one row's values but time.

        ``kinds``: each column's :class:`~orchestrator.fmu.types.Kind`, that of its variable.
        """
        kind = lambda column: self.parts[column.split(".", 1)[0]].inst.kinds[column.split(".", 1)[1]]  # noqa: E731
        if record is None:
            columns = [f"{p.name}.{o}" for p in self.parts.values() for o in p.outputs]
            return columns, [kind(c) for c in columns], lambda: self.values
        getters, columns, problems = [], [], []
        for i, (name, variable) in enumerate(record):
            part = self.parts[name]
            for v in ([variable] if variable else part.outputs):
                if v in part.outputs:
                    getters.append((None, self.slot[(name, v)]))
                elif v in part.inputs:
                    getters.append((part, part.inputs.index(v)))
                else:
                    problems.append(f"{self.source}: record[{i}]: {name}.{v}: {part.inst.path.name} has no "
                                    f"output or input of that name")
                    continue
                columns.append(f"{name}.{v}")
        if problems:
            raise ScenarioError(problems)
        values = self.values
        return columns, [kind(c) for c in columns], lambda: [values[k] if p is None else p.last_set[k]
                                                             for p, k in getters]

    def timing_record(self):
        """Per timed component: its settings, every sampling instant, the actuation instants, the dropped samples."""
        return self._timing


def _conversion(system, link):
    """The function that converts what ``link``'s source gives to its target's type, or None if none is asked."""
    if not link.convert:
        return None
    source, target = system.instance(link.source), system.instance(link.target)
    return converter(source.kinds[link.output], target.kinds[link.input])


def _converting(write, conversions):
    """``write``, converting the values it is given where ``conversions`` (one per input, or None) say so."""
    if not any(conversions):
        return write
    return lambda values: write([v if f is None else f(v) for f, v in zip(conversions, values)])


def _checker(part, scenario):
    """``check(values) -> reason or ''`` for one component's outputs (see the master's notes).

    Only its float outputs are checked: the others cannot diverge.
    """
    floats = [k for k, o in enumerate(part.outputs) if part.inst.kinds[o].is_float]
    name, outputs = part.name, [part.outputs[k] for k in floats]
    if name == "controller":
        limit, beyond = scenario.state_limit, f"master.state_limit = {scenario.state_limit:g} rad"
    else:
        limit, beyond = scenario.divergence_limit, f"{scenario.divergence_limit:g} rad"
    angles = [k for k, o in enumerate(outputs) if _unit(part.inst, o) == "rad"]
    fault = outputs.index("fault") if "fault" in outputs else None
    isfinite = math.isfinite

    def check(values):
        if fault is not None and values[fault] != 0.0:
            off = [f"{name}.{i} = {v}" for i, v in zip(part.inputs, part.last_set or ())
                   if isinstance(v, float) and not isfinite(v)]
            return f"{', '.join(off)}: motor off" if off else f"{name}.fault = {values[fault]:g}"
        if not isfinite(sum(values)):
            for k, v in enumerate(values):
                if not isfinite(v):
                    return f"{name}.{outputs[k]} = {v}"
        for k in angles:
            if abs(values[k]) > limit:
                return f"|{name}.{outputs[k]}| = {abs(values[k]):.6g} rad > {beyond}"
        return ""

    if len(floats) == len(part.outputs):
        return check
    return lambda values: check([values[k] for k in floats])


def _unit(inst, variable):
    return unit_of(inst.variables[variable])
