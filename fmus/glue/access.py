"""The value getters and setters that the runtime calls: fast for outputs and inputs, and never raising.

Reals are read and set on every sample. A read of outputs only takes them from their groups
(:mod:`fmus.glue.outputs`) by their positions, and a write of inputs only stores them straight
into the instance by their names; both are planned once per tuple of value references. Any
other access goes through the runtime's own getter or setter. When one fails, each value is
read or set again alone: a getter returns the runtime's fallback for a value it cannot read
(NaN for a Real), a setter skips a value it cannot or may not set, and each logs. The fast paths
are written inside the guards, not called from them: a call more per access would cost.
"""
from .. import fmi_backend as fmi
from .sigint import entry_point

Status = fmi.Status


class ValueAccess:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: every getter and setter of the runtime, guarded.

    Its attributes, set up by ``GlueSlave.__init__``: ``_output_index``, ``_input_index`` (filled by
    ``declare_signals``), ``_read_plans`` and ``_write_plans``; ``_real_getters`` and ``_fixed_vrs``
    are made when first needed.
    """

    def _set_input(self, name, value):
        self.__dict__[name] = value
        self._outputs = None

    def _read_plan(self, key):
        """For the getter: ``(groups, positions)`` of the value references ``key``, or () unless all are outputs.

        ``groups``: the output groups they are in (:meth:`.OutputCache.output_groups`); ``positions``: of each output.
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
        """For the setter: the input names of the value references ``key``, or () unless all are inputs.

        The setter stores them as :meth:`_set_input` does.
        """
        index = self._input_index
        plan = tuple(index[vr] for vr in key) if key and all(vr in index for vr in key) else ()
        if len(self._write_plans) < 256:
            self._write_plans[key] = plan
        return plan

    def _tabulate_real_getters(self):
        self._real_getters = {vr: v.getter for vr, v in self.vars.items()
                              if isinstance(v, fmi.REAL_TYPE) and not getattr(v, "dimensions", None)}
        return self._real_getters


def _guarded_getter(name, fallback):
    """The runtime's getter ``name``, which returns ``fallback`` (and logs) for a value it cannot read.

    Reals are read on every sample: they skip the runtime's per-variable type checks. A read of
    outputs only takes them from their groups, each computed once per change
    (:meth:`fmus.glue.outputs.OutputCache.output`), by their positions, kept per tuple of value
    references; any other read of Reals goes through a table of the Real variables' getters
    (anything else takes the runtime's path).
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
    return entry_point(get)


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
    return entry_point(set_)


def _variable_name(slave, vr):
    variable = slave.vars.get(vr)
    return variable.name if variable is not None else f"value reference {vr!r} (no such variable)"


for _name, _fallback in fmi.GETTERS.items():
    setattr(ValueAccess, _name, _guarded_getter(_name, _fallback))
for _name in fmi.SETTERS:
    setattr(ValueAccess, _name, _guarded_setter(_name))
del _name, _fallback
