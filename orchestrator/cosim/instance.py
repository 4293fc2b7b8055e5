"""One FMU instance driven through fmpy at the FMU2Slave level, by variable name."""
import ctypes
import difflib
import itertools
import os
import shutil
import tempfile
import weakref
import zipfile
from pathlib import Path

from fmpy import calloc, extract, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference)
from fmpy.fmi1 import FMICallException
from fmpy.simulation import instantiate_fmu

from ..fmu.description import FmuError, read_description, unit_of
from ..storage import pid_alive


_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_WARNING = 1  # the worst status that lets a call count as done (fmi2Warning, fmi3Warning)
_FATAL = 4  # fmi2Fatal and fmi3Fatal: no further call is allowed on any instance, not even freeInstance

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


def _check_pythonfmu_files(path, description):
    """Raise FmuError if a pythonfmu FMU lacks the entry script its C layer loads: without it the host crashes."""
    if not (description.generationTool or "").startswith("PythonFMU"):
        return
    pointer = "resources/slavemodule.txt"
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            module = archive.read(pointer).decode(errors="replace").strip() if pointer in names else None
    except zipfile.BadZipFile as error:
        raise FmuError(f"{path} cannot be unpacked: {error}") from None
    needed = pointer if module is None else f"resources/{module}.py"
    if needed not in names:
        raise FmuError(f"{path} is a {description.generationTool} FMU without {needed}, so it cannot run; "
                       f"rebuild it")


_UNPACKED = "flexcosim-fmu-"  # + "<pid>-<model>-<random>": the folders that FmuInstance unpacks into


def remove_dead_unpacked():
    """Remove the unpacked FMU folders of flexcosim processes that were killed before they could.

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    removed = []
    for folder in Path(tempfile.gettempdir()).glob(f"{_UNPACKED}*"):
        pid = folder.name[len(_UNPACKED):].partition("-")[0]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _extract(path):
    """Unpack an FMU into a new temporary folder, removed again if unpacking fails."""
    folder = tempfile.mkdtemp(prefix=f"{_UNPACKED}{os.getpid()}-{Path(path).stem}-")
    try:
        return extract(str(path), folder)
    except Exception as error:  # zipfile.BadZipFile (a bad CRC), zlib.error, OSError, fmpy's bare Exceptions
        shutil.rmtree(folder, ignore_errors=True)
        raise FmuError(f"{path} cannot be unpacked: {error}") from None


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
    """

    def __init__(self, path, instance_name):
        self.path = Path(path)
        self.name = instance_name
        self.description = read_description(self.path)
        if self.description.coSimulation is None:
            raise FmuError(f"{self.path} does not support co-simulation")
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages = []
        self.fatal = False
        _check_pythonfmu_files(self.path, self.description)
        self._unzip = _extract(self.path)
        try:
            if self.description.fmiVersion == "2.0":
                self.slave = self._instantiate_fmi2()
            else:
                self.slave = instantiate_fmu(self._unzip, self.description, fmi_type="CoSimulation",
                                             debug_logging=True, logger=self._log)
        except Exception as error:
            shutil.rmtree(self._unzip, ignore_errors=True)
            raise FmuError(f"{self.name}: cannot instantiate {self.path}: {error}{self._last_message()}") from None
        self._vr = {name: v.valueReference for name, v in self.variables.items()}
        self.fmi3 = self.description.fmiVersion.startswith("3")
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
                          modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=None,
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
        """The FmuError for a failed call, noting a fatal status (see :meth:`close`)."""
        self.fatal = self.fatal or getattr(error, "status", None) == _FATAL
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

    def check_value(self, name, value):
        """Raise FmuError unless ``value`` fits the declared type of variable ``name``."""
        self.refs([name])
        kind = self.variables[name].type
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        integer = isinstance(value, int) and not isinstance(value, bool)
        ok = {"Real": number, "Float64": number, "Integer": integer, "Int32": integer,
              "Boolean": isinstance(value, bool), "String": isinstance(value, str)}.get(kind, False)
        if not ok:
            raise FmuError(f"{self.name}: {name} is {kind}, got {type(value).__name__} {value!r}")

    def initialize(self, parameters=None, start_time=0.0):
        """Set parameters (checked against the model description) and initialise."""
        parameters = dict(parameters or {})
        for name, value in parameters.items():
            self.check_value(name, value)
        if self.fmi3:
            self._call("enterInitializationMode", self.slave.enterInitializationMode, None, start_time)
            setters = {"Float64": self.slave.setFloat64, "Int32": self.slave.setInt32,
                       "Boolean": self.slave.setBoolean, "String": self.slave.setString}
        else:
            self._call("setupExperiment", self.slave.setupExperiment, None, start_time)
            self._call("enterInitializationMode", self.slave.enterInitializationMode)
            setters = {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
                       "Boolean": self.slave.setBoolean, "String": self.slave.setString}
        for name, value in parameters.items():
            setter = setters[self.variables[name].type]
            self._call(f"setting {name}", setter, self.refs([name]), [value])
        try:  # an FMU that logs an error returns fmi2Error / fmi3Error (flexcosim's do), or may return OK
            self.slave.exitInitializationMode()
            failure = None
        except Exception as error:
            failure = self._failed("exitInitializationMode", error)
        errors = [m for m in self.messages if m.startswith(("[error]", "[fatal]"))]
        if errors:
            raise FmuError(f"{self.name}: initialisation failed: {errors[-1]}")
        if failure is not None:
            raise failure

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

    def get(self, names):
        """Real (Float64) values of named variables."""
        getter = self.slave.getFloat64 if self.fmi3 else self.slave.getReal
        return self._call("getReal", getter, self.refs(names))

    def set(self, names, values):
        """Set Real (Float64) variables by name."""
        setter = self.slave.setFloat64 if self.fmi3 else self.slave.setReal
        self._call("setReal", setter, self.refs(names), list(values))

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
        """Terminate, free the instance and remove its unpacked files.

        After a fatal status FMI allows no further call, so the instance is only abandoned.
        """
        try:
            if not self.fatal:
                self._call("terminate", self.slave.terminate)
                self._call("freeInstance", self.slave.freeInstance)
        finally:
            shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
