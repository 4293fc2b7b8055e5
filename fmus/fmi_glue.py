"""FMI glue shared by the FMUs: variables with units, FMU state, errors.

The same glue serves FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3): the
builder bundles ``fmi2_backend.py`` or ``fmi3_backend.py`` as
``fmi_backend``, which supplies the runtime's classes and its way of writing
units. :class:`GlueSlave` declares every variable once with its unit and
description, and ``get/setFMUstate`` save every attribute named in
``state_attributes`` (the runtimes save only registered variables).

No Python exception of any kind may leave an FMI call: pythonfmu 0.7.0
reports it as fmi2Fatal after releasing the slave object, and releases it
again in fmi2FreeInstance, which crashes the host. A KeyboardInterrupt (a
BaseException, raised wherever Python code runs when Ctrl-C arrives) takes
the same path. So every method the runtime calls catches BaseException:

- bad parameters are logged with status fmi2Error at exitInitializationMode,
  and every later doStep is refused, naming the problem again;
- a wrong doStep (before exitInitializationMode, a step that is not finite
  and > 0) is refused and leaves the state as it was;
- a KeyboardInterrupt sets :attr:`GlueSlave.interrupted`; inside doStep the
  step is refused with :data:`fmus.faults.INTERRUPTED` in its log message
  and the state is that before the step; in any other call the call
  completes (a getter or setter logs a warning) and the next doStep reports it;
- getters return a defined value (NaN for a Real that cannot be computed),
  setters skip a value they cannot set, and setFMUstate refuses anything that
  is not a state of this FMU (see :func:`fmus.faults.checked_state`); each logs.

One window remains that no ``try`` can close: a SIGINT that arrives while
the host is calling into the FMU is raised at the very first instruction of
the method the runtime calls, before its ``try``. :class:`_SigintGuard`, put
in front of the host's SIGINT handler when the first instance is created in
the main thread, defers exactly those: in the frame of one of these methods
it records the interrupt for the next doStep instead of raising; anywhere
else it calls the host's handler.

The runtime's C++ layer also corrupts the host's heap at exit unless its
interpreter guard is released first; each instance arranges that with
:func:`fmus.runtime_state.release_at_exit`.

A refused doStep returns the runtime's closest status (``fmi_backend.STEP_RESULTS``):
fmi3Error in FMI 3.0, fmi2Discard in FMI 2.0 (pythonfmu 0.7.0 cannot return fmi2Error).
The FMU's Linux binary, a loader in front of the runtime's (``orchestrator/fmu/loader``),
returns at least the status of the worst message logged during a call, so that what is
logged here with ``Status.error`` makes the call return fmi2Error / fmi3Error, and a
``Status.warning`` fmi2Warning / fmi3Warning.
A doStep changes the instance in one ``__dict__.update``, so that an
interrupt leaves either the old state or the new one.
"""
import copy
import dataclasses
import functools
import json
import math
import operator
import os
import signal
import threading
from xml.etree.ElementTree import Element

from . import faults
from . import fmi_backend as fmi
from . import runtime_state, units
from .controller import interface
from .numerics import Tolerances, euler_step, rk4_integrate
from .signals import checked_feedthrough

Causality, Status = fmi.Causality, fmi.Status

#: Interrupts caught by the static state (de)serializers, which have no instance: the next doStep reports them.
_STATIC_INTERRUPTS = []
#: The experiment a tool runs by default: the paper's, 20 s in steps of 1 ms, at the plant integrator's
#: relative tolerance (a strict checker warns on a DefaultExperiment without one).
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.001",
                      "tolerance": repr(Tolerances().rtol)}
#: Set by the builder (orchestrator/fmu/build.py) for the run that writes the model description: the
#: model's ``version`` (flexcosim's version) and its GUID / instantiationToken (from the sources' digest).
VERSION_VARIABLE, TOKEN_VARIABLE = "FLEXCOSIM_MODEL_VERSION", "FLEXCOSIM_INSTANTIATION_TOKEN"
#: Serialised in place of a state that cannot be serialised.
_NOT_A_STATE_BLOB = json.dumps({faults.NOT_A_STATE: "serializeFMUstate could not serialize this state"}).encode()


class GlueSlave(fmi.Slave):
    """Base slave: declaration helpers, units, complete FMU state, and FMI calls that never raise."""

    author = "flexcosim"
    license = "MIT"
    #: Output name -> the input names it depends on at the same instant, as the equations declare it (set
    #: by each FMU class); the model description's ``dependencies``. The build refuses one that misses an output.
    feedthrough: dict
    _serialized = (None, b"")  # the last (state, bytes) of _fmu_state_to_bytes: its two calls must agree

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        runtime_state.release_at_exit(self.resources)  # else the host's exit can corrupt its heap
        _guard_sigint()
        self.state_attributes = []
        self.finite_attributes = {"now"}  # state attributes that must be finite in a restored state
        self._units = []
        self._output_names = []
        self.failure = ""
        self.mode = "instantiated"  # then "initialization", "stepping", "terminated"
        self.now = 0.0  # the current communication point [s]
        self.state_attributes.append("now")
        self.interrupted = False  # a KeyboardInterrupt arrived inside one of this instance's FMI calls
        self._pending = ""  # the call it arrived in, until a doStep has reported it
        self._outputs = None  # the outputs, once a read has computed some after a change (see :meth:`output`)
        self._uncomputed = set()  # the output groups whose values in _outputs are placeholders
        self._output_index = {}  # value reference -> position of each output
        self._input_index = {}  # value reference -> name of each input (of declare_signals)
        self._read_plans = {}  # tuple of value references -> (their groups, their positions), or ()
        self._write_plans = {}  # tuple of value references -> their input names, or () (see _guarded_setter)
        self._nonfinite = set()  # outputs last seen non-finite (logged when they become so)
        self._revision = 0  # bumped whenever the internal state changes
        fmi.declare_time(self)
        if "time" in self.state_attributes:
            self.finite_attributes.add("time")

    def declare(self, name, causality, unit, description, getter=None, start=None, setter=None, minimum=None):
        """Register a Real variable; outputs are ``initial=exact`` (fmpy validate wants it).

        ``minimum`` is the ``min`` it declares. A unit is refused unless :data:`fmus.units.BASE_UNITS`
        defines it (:class:`fmus.units.UnknownUnitError`).
        """
        if unit:
            units.base_unit(unit)
        kwargs = dict(causality=causality, description=description, getter=getter, minimum=minimum)
        if setter is not None:
            kwargs["setter"] = setter
        if causality == Causality.parameter:
            kwargs["variability"] = fmi.Variability.fixed
        elif causality == Causality.output:
            kwargs["initial"] = fmi.Initial.exact
            self._output_names.append(name)
        if getter is None:
            setattr(self, name, float(start))
            self.state_attributes.append(name)
        variable = fmi.Float(name, unit, **kwargs)
        self.register_variable(variable)
        if unit and unit not in self._units:
            self._units.append(unit)
        return variable.value_reference

    def declare_string(self, name, description, start):
        """Register a fixed String parameter."""
        setattr(self, name, start)
        self.state_attributes.append(name)
        self.register_variable(
            fmi.String(name, causality=Causality.parameter, variability=fmi.Variability.fixed,
                       description=description)
        )

    def declare_parameters(self, *parameter_classes):
        """Register every field of parameter dataclasses as a fixed parameter (String for a choice)."""
        for parameter_class in parameter_classes:
            for f in dataclasses.fields(parameter_class):
                if isinstance(f.default, str):
                    self.declare_string(f.name, f.metadata["description"], f.default)
                else:
                    self.declare(f.name, Causality.parameter, f.metadata["unit"], f.metadata["description"],
                                 start=f.default, minimum=f.metadata.get("minimum"))

    def declare_signals(self, signals, causality):
        """Register signals (:class:`fmus.signals.Signal`): inputs, or the outputs of :meth:`compute_outputs`."""
        for each in signals:
            if causality == Causality.output:
                k = len(self._output_names)  # its position in compute_outputs
                vr = self.declare(each.name, causality, each.unit, each.description, getter=lambda k=k: self.output(k))
                self._output_index[vr] = k
            else:  # setting an input invalidates the outputs
                vr = self.declare(each.name, causality, each.unit, each.description, start=0.0,
                                  setter=lambda value, name=each.name: self._set_input(name, value))
                self._input_index[vr] = each.name

    def _tabulate_real_getters(self):
        self._real_getters = {vr: v.getter for vr, v in self.vars.items()
                              if isinstance(v, fmi.REAL_TYPE) and not getattr(v, "dimensions", None)}
        return self._real_getters

    def _set_input(self, name, value):
        self.__dict__[name] = value
        self._outputs = None

    def _read_plan(self, key):
        """For the getter: ``(groups, positions)`` of the value references ``key``, or () unless all are outputs.

        ``groups``: the output groups they are in (:meth:`output_groups`); ``positions``: of each output.
        """
        index, group_of = self._output_index, self._output_layout()[1]
        plan = ()
        if key and all(vr in index for vr in key):
            positions = tuple(index[vr] for vr in key)
            plan = (tuple(sorted({group_of[k] for k in positions})), positions)
        if len(self._read_plans) < 256:  # a host reads a few sets of variables, over and over
            self._read_plans[key] = plan
        return plan

    def _write_plan(self, key):
        """The names of the value references ``key``, or () unless all are inputs (for the setter; see :meth:`_set_input`)."""
        index = self._input_index
        plan = tuple(index[vr] for vr in key) if key and all(vr in index for vr in key) else ()
        if len(self._write_plans) < 256:
            self._write_plans[key] = plan
        return plan

    def build_parameters(self, parameter_class, values=None):
        """The parameter dataclass from ``values`` (default: the current ones); a bad value raises ParameterError."""
        values = vars(self) if values is None else values
        return parameter_class(**{f.name: values[f.name] for f in dataclasses.fields(parameter_class)})

    def output(self, k):
        """The k-th output; its group of :meth:`output_groups` is computed once per change of state or inputs.

        Parameters
        ----------
        k : int
            The output's position in the order of declaration.

        Returns
        -------
        float
            Never raises: all outputs of a group are NaN (logged as an error) if they cannot be computed,
            and an output that becomes non-finite (an overflow to inf, a NaN) is logged as a warning.
        """
        group = self._output_layout()[1][k]
        values = self._outputs
        if values is None or group in self._uncomputed:
            values = self._computed((group,))
        return values[k]

    def compute_outputs(self):
        """Every output, in the order of declaration (subclasses)."""
        raise NotImplementedError

    def output_groups(self):
        """The outputs in the order of declaration, in groups that can be computed apart: ``((count, compute), ...)``.

        ``compute()`` gives the group's ``count`` values, the same as :meth:`compute_outputs` gives for
        them. A read computes only the groups of what it reads, each by its own ``compute``; a read of
        every group after a change, by :meth:`compute_outputs` (all at once, which shares their work).
        So a host that reads the plant's angles computes no energy. Default: one group.
        """
        return ((len(self._output_names), self.compute_outputs),)

    def _output_layout(self):
        """``(groups, group of each output position, slice of each group)`` of :meth:`output_groups`, made once."""
        layout = self.__dict__.get("_layout")
        if layout is None:
            groups = self.output_groups()
            of = tuple(g for g, (count, _) in enumerate(groups) for _ in range(count))
            if len(of) != len(self._output_names):
                raise ValueError(f"{type(self).__name__}: output_groups give {len(of)} values for "
                                 f"{len(self._output_names)} outputs")
            ends = [0]
            for count, _ in groups:
                ends.append(ends[-1] + count)
            layout = self._layout = (groups, of, tuple(map(slice, ends[:-1], ends[1:])))
        return layout

    def _computed(self, groups):
        """The outputs (:attr:`_outputs`, all of them in order), with those of ``groups`` computed.

        Until every group is, the values of the :attr:`_uncomputed` ones are NaN placeholders, never read.
        ``_uncomputed`` is always set before the placeholders are stored, so that an interrupt between
        the two leaves nothing a later read takes for a value.
        """
        parts, _, slices = self._output_layout()
        values, names = self._outputs, self._output_names
        if values is None:
            self._uncomputed = set(range(len(parts)))
            every = self._all_at_once() if len(groups) == len(parts) else None
            values = self._outputs = [math.nan] * len(names) if every is None else every
            if every is not None:
                self._uncomputed.clear()
        for group in self._uncomputed.intersection(groups):
            values[slices[group]] = self._floats(parts[group][1], names[slices[group]])
            self._uncomputed.discard(group)
        return values

    def _all_at_once(self):
        """:meth:`compute_outputs` as a list of floats, or None if it fails (each group is then computed apart,
        so that only the group that fails is NaN, as when the groups are read one by one)."""
        try:
            values = list(map(float, self.compute_outputs()))
        except Exception:  # noqa: BLE001 - the groups, computed apart, name what fails
            return None
        if len(values) != len(self._output_names):
            return None
        if self._nonfinite or not math.isfinite(sum(values)):  # a sum is finite only if every term is
            self._note_nonfinite(self._output_names, values)
        return values

    def _floats(self, compute, names):
        """``compute()`` as floats, one per name; NaN for each (logged as an error) if it cannot be computed."""
        try:
            values = tuple(map(float, compute()))
            if len(values) != len(names):
                raise ValueError(f"{len(values)} values for {len(names)} outputs")
        except Exception as error:  # see the module docstring
            values = (math.nan,) * len(names)
            self.log(f"outputs {', '.join(names)} at t = {self.now!r} cannot be computed ({error!r}): they are NaN",
                     Status.error)
        if self._nonfinite or not math.isfinite(sum(values)):  # a sum is finite only if every term is
            self._note_nonfinite(names, values)
        return values

    def _note_nonfinite(self, names, values):
        bad = {name: v for name, v in zip(names, values) if not math.isfinite(v)}
        for name in bad.keys() - self._nonfinite:
            self.log(f"output {name} = {bad[name]!r} at t = {self.now!r} is not finite", Status.warning)
        self._nonfinite = (self._nonfinite - set(names)) | set(bad)

    def configure(self):
        """Validate parameters and set up the internal state (subclasses); may raise ParameterError."""

    def advance(self, current_time, step_size):
        """One communication step (subclasses), without changing the instance.

        Returns
        -------
        values : dict
            The new values of the attributes the step changes; the glue sets them all at once.
        status : Status
            ``Status.ok``, or ``Status.warning`` for a step that logged a warning.
        """
        raise NotImplementedError

    def derived(self, values):
        """Attributes that follow from the saved ones, as a dict (hook); may raise ParameterError.

        ``values`` maps every name of ``state_attributes`` to a value; setFMUstate calls this
        before it changes anything, and refuses the state if it raises.
        """
        return {}

    # -- FMI calls: each returns a defined result, no exception leaves it (see the module docstring) --

    def _caught(self, call, error, completed=False):
        """Log an exception that an FMI call caught; a KeyboardInterrupt is reported by the next doStep.

        ``completed``: the call did its work all the same, so an interrupt is only a warning for it (the
        next doStep is refused with the error); an interrupt in a call that did not complete is an error.
        """
        if isinstance(error, KeyboardInterrupt):
            self.interrupted = True
            self._pending = self._pending or call
            self.log(f"{call} was {faults.INTERRUPTED}; the next doStep reports it",
                     Status.warning if completed else Status.error)
        else:
            self.log(f"{call} failed: {error!r}", Status.error)

    def setup_experiment(self, start_time, *rest):
        try:
            self.now = float(start_time)
        except BaseException as error:
            self._caught("setupExperiment", error)

    def enter_initialization_mode(self):
        try:
            self.mode = "initialization"
        except BaseException as error:
            self._caught("enterInitializationMode", error)

    def exit_initialization_mode(self):
        try:
            self._revision += 1
            self._outputs = None
            self.mode = "stepping"
            self.configure()
        except Exception as error:  # bad parameters: every doStep is refused
            self.failure = f"{self.instance_name}: {error}"
            self.log(self.failure, Status.error)
        except BaseException as error:
            self.failure = f"{self.instance_name}: exitInitializationMode was {faults.INTERRUPTED}"
            self._caught("exitInitializationMode", error)

    def terminate(self):
        try:
            self.mode = "terminated"
        except BaseException as error:
            self._caught("terminate", error)

    def do_step(self, current_time, step_size):
        revision = self._revision
        try:
            return self._step(current_time, step_size)
        except BaseException as error:
            return self._step_failed(current_time, error, self._revision != revision)

    def _refuse(self, message, status=Status.error):
        self.log(message, status)
        return fmi.STEP_RESULTS[status]

    def _step(self, current_time, step_size):
        if self._pending or _STATIC_INTERRUPTS:
            where = self._pending or _STATIC_INTERRUPTS.pop()
            self._pending = ""
            return self._refuse(f"doStep at t = {current_time!r} refused: {where} was {faults.INTERRUPTED}")
        if self.mode != "stepping":
            why = "terminated" if self.mode == "terminated" else "not initialized (call exitInitializationMode first)"
            return self._refuse(f"doStep at t = {current_time!r} refused: the FMU is {why}")
        problem = faults.step_problem(current_time, step_size)
        if problem:
            return self._refuse(f"doStep at t = {current_time!r} refused: {problem}; the state is unchanged")
        if self.failure:
            return self._refuse(f"doStep refused: {self.failure}")
        try:
            values, status = self.advance(current_time, step_size)
        except Exception as error:  # see the module docstring
            return self._refuse(f"doStep at t = {current_time!r} failed: {error}", Status.discard)
        values.update(fmi.step_done(self, current_time, step_size), now=current_time + step_size,
                      _revision=self._revision + 1, _outputs=None)
        result = fmi.STEP_RESULTS[status]
        self.__dict__.update(values)  # the step takes effect here, at once
        return result

    def _step_failed(self, current_time, error, done):
        if not isinstance(error, KeyboardInterrupt):
            return self._refuse(f"doStep at t = {current_time!r} failed: {error!r}; the state is unchanged")
        self.interrupted = True
        if done:  # it arrived after the step took effect: the step stands, the next doStep reports it
            self._pending = f"doStep at t = {current_time!r}"
            return fmi.STEP_RESULTS[Status.ok]
        return self._refuse(f"doStep at t = {current_time!r} was {faults.INTERRUPTED}; the state is unchanged")

    def _get_fmu_state(self):
        try:
            return {name: copy.deepcopy(getattr(self, name)) for name in self.state_attributes}
        except BaseException as error:
            self._caught("getFMUstate", error)
            return {faults.NOT_A_STATE: f"getFMUstate of {self.instance_name} failed ({error!r})"}

    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except BaseException as error:
            self._caught("setFMUstate", error)

    def _restore(self, state):
        try:
            values = faults.checked_state(state, self._get_fmu_state(), self.finite_attributes)
            values.update(self.derived(values))
        except Exception as error:  # StateError, ParameterError: change nothing
            self.log(f"setFMUstate refused, {self.instance_name} is unchanged: {error}", Status.error)
            return
        values.update(_revision=self._revision + 1, _outputs=None)
        self.__dict__.update(values)  # the state takes effect here, at once

    @staticmethod
    def _fmu_state_to_bytes(state):
        try:
            if GlueSlave._serialized[0] is state:  # the runtime asks for the size, then for the bytes
                return GlueSlave._serialized[1]
            blob = json.dumps(state).encode("utf-8")
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                _STATIC_INTERRUPTS.append("serializeFMUstate")
            blob = _NOT_A_STATE_BLOB
        GlueSlave._serialized = (state, blob)
        return blob

    @staticmethod
    def _fmu_state_from_bytes(data):
        try:
            return json.loads(bytes(data).decode("utf-8"))  # setFMUstate checks what it is
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                _STATIC_INTERRUPTS.append("deSerializeFMUstate")
            return {faults.NOT_A_STATE: f"the bytes given to deSerializeFMUstate are not a serialized FMU state"
                                        f" ({type(error).__name__}: {error})"}

    def to_xml(self, model_options=dict()):  # noqa: B006 - signature of pythonfmu
        inputs = [v.name for v in self.vars.values() if v.causality == Causality.input]
        feedthrough = checked_feedthrough(self.feedthrough, inputs, self._output_names)
        self._output_layout()  # groups that do not cover the outputs fail the build
        root = fmi.model_description(self, feedthrough, lambda: super(GlueSlave, self).to_xml(model_options))
        return complete_description(root, self._units)


def complete_description(root, declared_units):
    """Add to the runtime's model description what both FMI versions declare the same way.

    The ``UnitDefinitions`` (each unit with its SI exponents, :mod:`fmus.units`), the
    :data:`DEFAULT_EXPERIMENT`, and, where the builder passes them, the model's ``version`` and
    its GUID (``fmi_backend.TOKEN_ATTRIBUTE``). ``generationDateAndTime`` (optional) is dropped:
    a rebuild of unchanged sources writes the same description.
    """
    after = list(root).index(root.find("CoSimulation")) + 1
    root.insert(after, units.unit_definitions(declared_units))
    before = next(k for k, node in enumerate(root) if node.tag in ("VendorAnnotations", "ModelVariables"))
    root.insert(before, Element("DefaultExperiment", attrib=DEFAULT_EXPERIMENT))
    root.attrib.pop("generationDateAndTime", None)
    if os.environ.get(VERSION_VARIABLE):
        root.set("version", os.environ[VERSION_VARIABLE])
    if os.environ.get(TOKEN_VARIABLE):
        root.set(fmi.TOKEN_ATTRIBUTE, os.environ[TOKEN_VARIABLE])
    return root


def _guarded_getter(name, fallback):
    """The runtime's getter ``name``, which returns ``fallback`` (and logs) for a value it cannot read.

    Reals are read on every sample: they skip the runtime's per-variable type checks. A read of
    outputs only takes them from their groups, each computed once per change (:meth:`GlueSlave.output`),
    by their positions, kept per tuple of value references; any other read of Reals goes through
    a table of the Real variables' getters (anything else takes the runtime's path).
    """
    base = getattr(fmi.Slave, name)
    fast = name == fmi.REAL_GETTER

    def get(self, vrs):
        try:
            if fast:
                key = tuple(vrs)
                plan = self._read_plans.get(key)
                if plan is None:
                    plan = self._read_plan(key)
                if plan:
                    groups, positions = plan
                    values = self._outputs
                    if values is None or self._uncomputed and not self._uncomputed.isdisjoint(groups):
                        values = self._computed(groups)
                    return [values[k] for k in positions]
                getters = self.__dict__.get("_real_getters") or self._tabulate_real_getters()
                return [float(getters[vr]()) for vr in vrs]
            return base(self, vrs)
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                self._caught(name, error, completed=True)  # the values are read again below
            values = []
            for vr in vrs:
                try:
                    values.extend(base(self, [vr]))
                except BaseException as each:
                    self._caught(f"{name} of {_variable_name(self, vr)} (returned {fallback!r})", each)
                    values.append(fallback)
            return values

    get.__name__ = get.__qualname__ = name
    return get


def _guarded_setter(name):
    """The runtime's setter ``name``, which skips (and logs) a value it cannot or may not set.

    A fixed parameter may only be set before ``exitInitializationMode`` (FMI 2.0, 3.0); the
    runtimes would take it later and report it back while the model keeps the old value.
    Real inputs are set on every sample: a write of inputs only stores them straight into the
    instance (as their setters do) by their names, kept per tuple of value references.
    """
    base = getattr(fmi.Slave, name)
    fast = name == fmi.REAL_SETTER

    def set_(self, vrs, values):
        try:
            if fast:
                key = tuple(vrs)
                plan = self._write_plans.get(key)
                if plan is None:
                    plan = self._write_plan(key)
                if plan:
                    state = self.__dict__
                    for attribute, value in zip(plan, values):
                        state[attribute] = value
                    self._outputs = None
                    return
            if self.mode in ("stepping", "terminated"):
                fixed = self.__dict__.get("_fixed_vrs")
                if fixed is None:
                    fixed = self._fixed_vrs = {vr for vr, v in self.vars.items()
                                               if v.variability in (fmi.Variability.fixed, fmi.Variability.constant)}
                if not fixed.isdisjoint(vrs):
                    refused = [_variable_name(self, vr) for vr in vrs if vr in fixed]
                    self.log(f"{name} of {', '.join(refused)} after initialisation refused: a fixed parameter "
                             f"keeps the value it had at exitInitializationMode", Status.error)
                    kept = [(vr, value) for vr, value in zip(vrs, values) if vr not in fixed]
                    vrs, values = [vr for vr, _ in kept], [value for _, value in kept]
            base(self, vrs, values)
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                self._caught(name, error, completed=True)  # the values are set again below
            for vr, value in zip(vrs, values):
                try:
                    base(self, [vr], [value])
                except BaseException as each:
                    self._caught(f"{name} of {_variable_name(self, vr)} = {value!r} (ignored)", each)

    set_.__name__ = set_.__qualname__ = name
    return set_


def _variable_name(slave, vr):
    variable = slave.vars.get(vr)
    return variable.name if variable is not None else f"value reference {vr!r} (no such variable)"


for _name, _fallback in fmi.GETTERS.items():
    setattr(GlueSlave, _name, _guarded_getter(_name, _fallback))
for _name in fmi.SETTERS:
    setattr(GlueSlave, _name, _guarded_setter(_name))
del _name, _fallback

#: The code of every method the runtimes call: a KeyboardInterrupt must not be raised in their frames.
_ENTRY_CODES = frozenset(
    getattr(getattr(GlueSlave, name), "__code__", None)
    for name in ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "terminate",
                 "do_step", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
                 *fmi.GETTERS, *fmi.SETTERS)
) - {None}


class _SigintGuard:
    """A SIGINT handler in front of the host's: no KeyboardInterrupt in the frame of an FMI call's method.

    Python raises KeyboardInterrupt in whatever frame runs when it handles the signal. In the
    frame of a method the runtime calls (:data:`_ENTRY_CODES`), that can be its first
    instruction, before its ``try``: the exception would reach the runtime, which crashes the
    host. There the guard records the interrupt on the instance (the next doStep reports it,
    see :meth:`GlueSlave._step`); in every other frame it calls the host's handler.
    """

    def __init__(self, previous):
        self.previous_sigint_handler = previous

    def __call__(self, signum, frame):
        if frame is not None and frame.f_code in _ENTRY_CODES:
            slave = frame.f_locals.get("self")
            call = f"an FMI call ({frame.f_code.co_name})"
            if isinstance(slave, GlueSlave):
                slave.interrupted = True
                slave._pending = slave._pending or call
            else:  # a static method of the state serialisation
                _STATIC_INTERRUPTS.append(call)
            return None
        return self.previous_sigint_handler(signum, frame)


def _guard_sigint():
    """Put a :class:`_SigintGuard` in front of the SIGINT handler, unless one of this FMU is already in its chain."""
    try:
        if threading.current_thread() is not threading.main_thread():
            return  # Python runs signal handlers in the main thread only: no KeyboardInterrupt elsewhere
        current = handler = signal.getsignal(signal.SIGINT)
        while handler is not None:
            if isinstance(handler, _SigintGuard):
                return
            handler = getattr(handler, "previous_sigint_handler", None)
        if callable(current):  # not SIG_IGN, SIG_DFL or a handler outside Python: those raise nothing
            signal.signal(signal.SIGINT, _SigintGuard(current))
    except Exception:  # noqa: BLE001 - a host that forbids it keeps its handler as it is
        pass


class ControllerSlave(GlueSlave):
    """A controller FMU around a law module of :mod:`fmus.controller`.

    Outputs are computed from the current inputs and states when they are
    read (direct feedthrough), once per change of either. ``do_step``
    advances the states over the step with the inputs held, as
    ``observer_method`` says.
    """

    law = None  # the law module, set by each FMU class

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        law = self.law
        self.declare_parameters(*interface.fmu_parameters(law))
        self._P = law.Parameters()
        self.declare_signals(law.INPUT_SIGNALS, Causality.input)
        self._read_measurements = operator.attrgetter(*law.INPUTS)  # the inputs, in the law's order, as a tuple
        self.x_c = [0.0] * len(law.STATES)
        self.state_attributes.append("x_c")
        self.declare_signals(interface.output_signals(law), Causality.output)
        self.feedthrough = interface.feedthrough(law)

    def measurements(self):
        return list(self._read_measurements(self))

    def compute_outputs(self):
        return interface.outputs(self.law, self._P, self.x_c, self.measurements())

    def output_groups(self):
        return tuple((len(signals), functools.partial(self._law_outputs, compute))
                     for signals, compute in interface.output_groups(self.law))

    def _law_outputs(self, compute):
        return compute(self._P, self.x_c, self.measurements())

    def configure(self):
        self._P = self.build_parameters(self.law.Parameters)
        for options in interface.options(self.law):
            self.build_parameters(options)

    def derived(self, values):
        for options in interface.options(self.law):
            self.build_parameters(options, values)
        return {"_P": self.build_parameters(self.law.Parameters, values)}

    def advance(self, current_time, step_size):
        if not self.law.STATES:
            return {}, Status.ok
        y, state_derivative, P = self.measurements(), self.law.state_derivative, self._P
        f = lambda x: state_derivative(P, x, y)  # noqa: E731
        if self.observer_method == "euler":
            return {"x_c": euler_step(f, self.x_c, step_size)}, Status.ok
        return {"x_c": rk4_integrate(f, self.x_c, step_size, self.max_step)}, Status.ok
