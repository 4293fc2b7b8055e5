"""The FMI calls of an instance's life, and the error policy that every FMI call of the glue follows.

No Python exception of any kind may leave an FMI call: pythonfmu 0.7.0 reports it as fmi2Fatal
after releasing the slave object, and releases it again in fmi2FreeInstance, which crashes the
host. A KeyboardInterrupt (a BaseException, raised wherever Python code runs when Ctrl-C
arrives) takes the same path. So every method the runtime calls catches BaseException:

- bad parameters are logged with status fmi2Error at exitInitializationMode, and every later
  doStep is refused, naming the problem again;
- a wrong doStep (before exitInitializationMode, a step that is not finite and > 0) is refused
  and leaves the state as it was;
- a KeyboardInterrupt sets :attr:`FmiCalls.interrupted`; inside doStep the step is refused with
  :data:`fmus.faults.INTERRUPTED` in its log message and the state is that before the step; in
  any other call the call completes (a getter or setter logs a warning) and the next doStep
  reports it; :mod:`fmus.glue.sigint` covers the first instruction of a call, before its ``try``;
- getters return a defined value (NaN for a Real that cannot be computed), setters skip a value
  they cannot set (:mod:`fmus.glue.access`), and setFMUstate refuses anything that is not a state
  of this FMU (:mod:`fmus.glue.state`); each logs.

A refused doStep returns the runtime's closest status (``fmi_backend.STEP_RESULTS``): fmi3Error in
FMI 3.0, fmi2Discard in FMI 2.0 (pythonfmu 0.7.0 cannot return fmi2Error). The FMU's Linux binary,
a loader in front of the runtime's (``orchestrator/fmu/loader``), returns at least the status of
the worst message logged during a call, so that what is logged here with ``Status.error`` makes
the call return fmi2Error / fmi3Error, and a ``Status.warning`` fmi2Warning / fmi3Warning. A
doStep changes the instance in one ``__dict__.update``, so that an interrupt leaves either the
old state or the new one.
"""
from .. import faults
from .. import fmi_backend as fmi
from .sigint import STATIC_INTERRUPTS, entry_point

Status = fmi.Status


class FmiCalls:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: setupExperiment to terminate, doStep, and :meth:`_caught`.

    Its attributes, set up by ``GlueSlave.__init__``: ``mode``, ``now``, ``failure``, ``interrupted``,
    ``_pending`` and ``_revision``.
    """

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

    @entry_point
    def setup_experiment(self, start_time, *rest):
        try:
            self.now = float(start_time)
        except BaseException as error:
            self._caught("setupExperiment", error)

    @entry_point
    def enter_initialization_mode(self):
        try:
            self.mode = "initialization"
        except BaseException as error:
            self._caught("enterInitializationMode", error)

    @entry_point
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

    @entry_point
    def terminate(self):
        try:
            self.mode = "terminated"
        except BaseException as error:
            self._caught("terminate", error)

    @entry_point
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
        if self._pending or STATIC_INTERRUPTS:
            where = self._pending or STATIC_INTERRUPTS.pop()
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
        except Exception as error:  # the model cannot make this step: discarded, the state unchanged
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
