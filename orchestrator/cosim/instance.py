"""One FMU instance driven through fmpy at the FMU2Slave level, by variable name.

Every variable is read and written with the call its type requires (:mod:`orchestrator.fmu.types`).
The instance follows FMI's state machine, failing paths included: it is terminated only once it
has finished initialisation and no call has left it in error since, freed once, and after a fatal
status left alone. An FMU that needs what the master does not run (clocks, array variables as
inputs or outputs) is refused before it is instantiated. An FMI 3.0 FMU is instantiated without
event mode, early return and intermediate updates, which the standard lets every one run without.
"""
import ctypes
import difflib
import itertools
import logging
import shutil
import weakref
from pathlib import Path

from fmpy import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference)
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from ..fmu.description import FmuError, read_description, unit_of
from ..fmu.types import FLOAT64, kind_of
from . import access, unpacked


_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_WARNING = 1  # the worst status that lets a call count as done (fmi2Warning, fmi3Warning)
_ERROR = 3  # fmi2Error and fmi3Error: the instance may only be freed (or reset)
_FATAL = 4  # fmi2Fatal and fmi3Fatal: no further call is allowed on any instance, not even freeInstance
_LOG = logging.getLogger(__name__)

#: The live FMI 2.0 instances by the componentEnvironment of their callbacks (see :func:`_fmi2_log`).
_BY_ENVIRONMENT = weakref.WeakValueDictionary()
_ENVIRONMENTS = itertools.count(1)


def _fmi2_log(environment, *message):
    """The one FMI 2.0 logger of every instance: each message goes to the instance that its componentEnvironment names.

    fmpy formats FMI 2.0 messages in a native proxy (``fmpy.logging.addLoggerProxy``) that keeps a single,
    process-wide target, the logger of the latest ``addLoggerProxy``: with one logger per instance, every
    message would reach the instance created last. So every instance registers this same function, and the
    componentEnvironment, which the FMU passes back with each message, says whose message it is.
    """
    instance = _BY_ENVIRONMENT.get(environment)
    if instance is not None:
        instance._log(environment, *message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_log)  # kept for the whole process: fmpy's proxy points at it


def unknown_name(name, known, what):
    """An FmuError for an unknown variable name, listing the close matches.

    Parameters
    ----------
    name : str
        The variable name that was not found.
    known : list of str
        The names that exist, searched for up to three close matches.
    what : str
        What was searched, e.g. ``"plant (FlexJointPlant.fmu)"``; it starts the message.

    Returns
    -------
    FmuError
        The error, to be raised by the caller; its message suggests the close
        matches if there are any.
    """
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return FmuError(f"{what} has no variable {name!r}{hint}")


class FmuInstance:
    """A co-simulation FMU instance with named, type-checked access.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    instance_name : str
        Name of this instance (appears in messages).

    Attributes
    ----------
    kinds : dict
        Variable name -> its :class:`~orchestrator.fmu.types.Kind`.
    state : str
        Where it is in FMI's state machine: ``instantiated``, ``initialisation``, ``initialised``,
        ``error`` (a call returned an error: it may only be freed), ``fatal``, ``terminated`` or ``freed``.
    """

    def __init__(self, path, instance_name):
        self.path = Path(path)
        self.name = instance_name
        self.description = read_description(self.path)
        if self.description.coSimulation is None:
            raise FmuError(f"{self.path} does not support co-simulation")
        unpacked.check_supported(self.path, self.description)
        self.fmi3 = self.description.fmiVersion.startswith("3")
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.kinds = {name: kind_of(v, self.fmi3) for name, v in self.variables.items()}
        self.messages = []
        self.state = "instantiated"
        unpacked.check_pythonfmu_files(self.path, self.description)
        self._unzip = unpacked.extract(self.path)
        try:
            if self.fmi3:  # no event mode, early return or intermediate update: each FMU runs without them
                self.slave = FMU3Slave(guid=self.description.guid, unzipDirectory=self._unzip, instanceName=self.name,
                                       modelIdentifier=self.description.coSimulation.modelIdentifier)
                self.slave.instantiate(loggingOn=True, logMessage=self._log)
            else:
                self.slave = self._instantiate_fmi2()
        except Exception as error:
            shutil.rmtree(self._unzip, ignore_errors=True)
            raise FmuError(f"{self.name}: cannot instantiate {self.path}: {error}{self._last_message()}") from None
        self._vr = {name: v.valueReference for name, v in self.variables.items()}
        if self.fmi3:
            self._do_step = self.slave.doStep
        else:
            native, component = self._native("fmi2DoStep"), self.slave.component

            def do_step(time, step_size):
                status = native(component, time, step_size, 1)
                if status > _WARNING:
                    raise FMICallException(function="fmi2DoStep", status=status)

            self._do_step = do_step

    def _native(self, function):
        """``function``'s ctypes pointer, which returns its status unchecked: fmpy's wrapper costs two calls more.

        Falls back to that wrapper (which raises on a failing status) if this fmpy keeps no table of its functions.
        """
        return getattr(self.slave, "_functions", {}).get(function) or getattr(self.slave, function)

    def _instantiate_fmi2(self):
        """The FMU2Slave, instantiated as fmpy's ``instantiate_fmu`` does, with callbacks that name this instance."""
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _FMI2_LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = environment = next(_ENVIRONMENTS)
        try:  # fmpy's native proxy formats a message's printf arguments, which ctypes cannot pass to Python
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
        except Exception:  # noqa: BLE001 - without it the messages arrive unformatted
            pass
        _BY_ENVIRONMENT[environment] = self
        slave = FMU2Slave(guid=self.description.guid, unzipDirectory=self._unzip,
                          modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=self.name,
                          fmiCallLogger=None, requireFunctions=True)
        slave.instantiate(callbacks=callbacks, loggingOn=True)
        return slave

    def _log(self, *args):
        # FMI 2.0: (environment, instance, status, category, message); FMI 3.0: (environment, status, category,
        # message)
        status, message = args[-3], args[-1]
        text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
        self.messages.append(f"[{_STATUS[status] if 0 <= status < len(_STATUS) else status}] {text}")

    def _last_message(self):
        return f" ({self.messages[-1]})" if self.messages else ""

    def _failed(self, what, error):
        """The FmuError for a failed call, with the state it leaves the instance in (see :meth:`close`)."""
        status = getattr(error, "status", _ERROR)
        if status >= _FATAL:
            self.state = "fatal"
        elif status >= _ERROR and self.state != "fatal":
            self.state = "error"
        return FmuError(f"{self.name}: {what} failed: {error}{self._last_message()}")

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as error:
            raise self._failed(what, error) from None

    def names(self, causality, unit=None):
        """Names of the variables of one causality (and ``unit``, if given), in model-description order."""
        return [n for n, v in self.variables.items()
                if v.causality == causality and (unit is None or unit_of(v) == unit)]

    def refs(self, names):
        """Value references for variable names; an unknown name raises with close matches."""
        try:
            return [self._vr[n] for n in names]
        except KeyError as missing:
            raise unknown_name(missing.args[0], list(self.variables), f"{self.name} ({self.path.name})") from None

    def start(self, name):
        """The start value that the model description declares for a variable, as a Python value (None if none)."""
        return self.kinds[name].parse(self.variables[name].start)

    def check_value(self, name, value):
        """Raise FmuError unless ``value`` fits the declared type of variable ``name`` (and an integer's range)."""
        self.refs([name])
        kind = self.kinds[name]
        if not kind.fits(value):
            declared = self.variables[name].type
            typed = declared if declared == kind.name else f"{declared} ({kind.name})"
            raise FmuError(f"{self.name}: {name} is {typed}, got {type(value).__name__} {value!r}")

    def initialize(self, parameters=None, start_time=0.0):
        """Set parameters (checked against the model description) and initialise."""
        parameters = dict(parameters or {})
        for name, value in parameters.items():
            self.check_value(name, value)
        if self.fmi3:
            self._call("fmi3EnterInitializationMode", self.slave.enterInitializationMode, None, start_time)
        else:
            self._call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time)
            self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)
        self.state = "initialisation"
        for name, value in parameters.items():
            self.writer([name])([self.kinds[name].python(value)])
        what = f"fmi{3 if self.fmi3 else 2}ExitInitializationMode"
        try:  # an FMU that logs an error returns fmi2Error / fmi3Error (flexcosim's do), or may return OK
            self.slave.exitInitializationMode()
            self.state, returned = "initialised", "returned OK"
        except Exception as error:
            failure = self._failed(what, error)
            status = getattr(error, "status", None)
            returned = f"returned status {status} ({_STATUS[status]})" if status in range(len(_STATUS)) else \
                f"failed: {error}"
        errors = [m for m in self.messages if m.startswith(("[error]", "[fatal]"))]
        if errors:
            raise FmuError(f"{self.name}: initialisation failed: {what} {returned}: {errors[-1]}")
        if self.state != "initialised":
            raise failure

    def _checked(self, function, names, call):
        """``call`` (an FMI ``function`` of ``names``, which returns a status) as one that raises FmuError."""

        def checked(*args):
            try:
                out = call(*args)
                status = out[0] if isinstance(out, tuple) else out
                if status > _WARNING:
                    raise FMICallException(function=function, status=status)
            except Exception as error:
                raise self._failed(f"{function} of {', '.join(names)}", error) from None
            return out

        return checked

    def _real_call(self, names, fmi2_function, fmi3_function):
        """A no-argument call of a Real get/set function over preallocated ctypes buffers, and its values."""
        refs = self.refs(names)
        vr = (fmi2ValueReference * len(refs))(*refs)
        value = (fmi2Real * len(refs))()
        what = fmi3_function if self.fmi3 else fmi2_function
        fn = self._native(what)
        args = (self.slave.component, vr, len(refs), value) + ((len(refs),) if self.fmi3 else ())

        def call():
            try:
                status = fn(*args)
                if status > _WARNING:
                    raise FMICallException(function=what, status=status)
            except Exception as error:
                raise self._failed(f"{what} of {', '.join(names)}", error) from None

        return call, value

    def real_reader(self, names):
        """A fast ``() -> list`` reading these Real variables."""
        call, value = self._real_call(names, "fmi2GetReal", "fmi3GetFloat64")

        def read():
            call()
            return list(value)

        return read

    def real_writer(self, names):
        """A fast ``(values) -> None`` setting these Real variables."""
        call, value = self._real_call(names, "fmi2SetReal", "fmi3SetFloat64")

        def write(values):
            value[:] = values
            call()

        return write

    def _groups(self, names, get):
        """``[(positions, checked call)]``: one native get (``get``) or set call per kind among ``names``."""
        self.refs(names)
        by_kind = {}
        for k, name in enumerate(names):
            by_kind.setdefault(self.kinds[name], []).append(k)
        out = []
        for kind, positions in by_kind.items():
            function = kind.function(self.fmi3, get)
            make = access.getter if get else access.setter
            call = make(self._native(function), self.slave.component, [self._vr[names[k]] for k in positions],
                        kind, self.fmi3)
            out.append((positions, self._checked(function, [names[k] for k in positions], call)))
        return out

    def reader(self, names):
        """A fast ``() -> list`` reading these variables, each with the call its type requires.

        Parameters
        ----------
        names : list of str

        Returns
        -------
        callable
            ``read() -> list`` of the values in the order of ``names`` (float, int, bool, str or bytes);
            for Float64 (Real) variables alone, :meth:`real_reader`. It raises FmuError for a failing call.
        """
        if all(self.kinds.get(n) is FLOAT64 for n in names):
            return self.real_reader(names)
        groups, n = self._groups(names, get=True), len(names)

        def read():
            out = [None] * n
            for positions, call in groups:
                for k, value in zip(positions, call()[1]):
                    out[k] = value
            return out

        return read

    def writer(self, names):
        """A fast ``(values) -> None`` setting these variables, each with the call its type requires.

        Parameters
        ----------
        names : list of str

        Returns
        -------
        callable
            ``write(values)``, the values in the order of ``names``; for Float64 (Real) variables alone,
            :meth:`real_writer`. It raises FmuError for a failing call.
        """
        if all(self.kinds.get(n) is FLOAT64 for n in names):
            return self.real_writer(names)
        groups = self._groups(names, get=False)

        def write(values):
            for positions, call in groups:
                call([values[k] for k in positions])

        return write

    def get(self, names):
        """Values of named variables, of any type."""
        return self.reader(names)()

    def set(self, names, values):
        """Set variables of any type by name."""
        self.writer(names)(list(values))

    def step(self, time, step_size):
        """One ``doStep`` from ``time`` over ``step_size``; FmuError (with the FMU's last message) if it fails."""
        try:
            self._do_step(time, step_size)
        except Exception as error:  # fmpy raises FMICallException for a failing status
            raise self._failed(f"doStep at t = {time:.9g}", error) from None

    def get_state(self):
        return self._call("getFMUstate", self.slave.getFMUState)

    def set_state(self, state):
        self._call("setFMUstate", self.slave.setFMUState, state)

    def close(self):
        """Terminate where FMI allows it, free the instance (once) and remove its unpacked files.

        Only an instance that finished initialisation, and that no call has left in error since,
        is terminated; after a fatal status FMI allows no further call, so the instance is then
        only abandoned. Each step is taken even if one before it failed.

        Raises
        ------
        FmuError
            The first failure, after everything was done.
        """
        failures = []
        try:
            if self.state == "initialised":
                try:
                    self._call(f"fmi{3 if self.fmi3 else 2}Terminate", self.slave.terminate)
                    self.state = "terminated"
                except FmuError as error:
                    failures.append(error)
            if self.state not in ("fatal", "freed"):
                try:
                    self._call(f"fmi{3 if self.fmi3 else 2}FreeInstance", self.slave.freeInstance)
                except FmuError as error:
                    failures.append(error)
                if self.state != "fatal":
                    self.state = "freed"
        finally:
            shutil.rmtree(self._unzip, ignore_errors=True)
        if failures:
            raise failures[0]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:
            close_quietly([self])


def close_quietly(instances):
    """Close instances after a failure: every one, each clean-up error logged as such and none raised.

    Parameters
    ----------
    instances : iterable of FmuInstance
        Closed in this order; the failure that led here stays the one reported.
    """
    for inst in instances:
        try:
            inst.close()
        except Exception as error:  # noqa: BLE001 - the failure before this one is the one reported
            _LOG.warning("while cleaning up after an earlier failure (reported on its own): %s", error)
