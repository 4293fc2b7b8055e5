"""The client's side of the executor seam: run specs on any executor, and write each run's files here.

:func:`execute` submits :class:`~orchestrator.execution.runspecs.RunSpec` s to
any :class:`concurrent.futures.Executor`, in chunks that an engine
(:mod:`orchestrator.execution.engines`) turns into results, and writes each
run's files here as its data arrive: workers write nothing.
:func:`run_all` does it on a :class:`~orchestrator.execution.executors.Backend`
with a progress bar; :func:`backend_for` opens one, and :func:`prepare` builds
the FMUs before the workers start.
"""
import concurrent.futures
import concurrent.futures.process

from ..cosim import runs
from ..cosim.scenario import validate
from ..cosim.system import fmu_files
from ..errors import FlexcosimError, WorkerLost
from ..storage import remove_leftovers
from . import engines, executors, worker


def execute(specs, executor, progress=None, stop=None, abort=None, share=None, tolerate=False, lost=None,
            engine=engines.FMU, keep=None):
    """Run specs on an executor, in the engine's chunks; write each run's files on this side as its data arrive.

    A worker writes nothing (:func:`orchestrator.execution.worker.work`); it
    builds the FMUs it lacks, so build them here first (:func:`prepare` does).
    At most ``engine.window`` runs are submitted ahead of those finished, and a
    result is let go once its files are written, so memory does not grow with
    the number of runs.

    Parameters
    ----------
    specs : iterable of RunSpec
        Usually :attr:`Plan.pending`; an iterator is consumed as the runs go.
    executor : concurrent.futures.Executor
        Any executor: threads, processes (spawn context), a Dask client's ``get_executor()``.
        It is not shut down.
    progress : callable, optional
        Called with each run's result as it arrives.
    stop : StopRequest, optional
        Looked at every 0.1 s (:func:`orchestrator.cosim.interrupts.deferred`).
    abort : callable, optional
        Called first when the runs end early (an error or a stop signal), e.g. to kill the workers.
    share : callable, optional
        ``share(data)`` gives what to send in place of a foreign FMU's bytes
        (:meth:`orchestrator.execution.executors.Backend.share`); default: the bytes.
    tolerate : bool
        A run that fails (a FlexcosimError, or metrics that fail) gives the status
        ``"failed: <reason>"`` and no files, instead of ending the sweep.
    lost : callable, optional
        ``lost() -> str or None``, looked at every 0.1 s: a worker that died
        (:attr:`orchestrator.execution.executors.Backend.lost`).
    engine : engine
        Runs the chunks (:data:`orchestrator.execution.engines.FMU` by default).
    keep : callable, optional
        ``keep(spec, outcome)``, in place of writing the run's files: what the caller does with
        each outcome (``(results, failures)`` or the FlexcosimError of that run); its return
        value is the run's entry in the list returned.

    Returns
    -------
    list of tuple
        ``(name, status, metrics)`` per run, in the order the runs finished (or what ``keep`` gives).

    Raises
    ------
    Exception
        The first error a worker raised; the runs not yet started are cancelled.
    PostprocessError
        A run's metrics failed (its files are written), unless ``tolerate``.
    WorkerLost
        A worker process died under a run (not on a stop signal); the runs finished before are written.
    Interrupted
        A stop signal arrived (it comes before any error of a run it also
        reached, :func:`_raise_for_worker`); the runs not yet started are cancelled.
    """
    todo, running, done, shared = _chunks(specs, engine.chunk_size), {}, [], {}

    def blobs(chunk):
        for _, sha, path in {entry for spec in chunk for entry in spec.shipped}:
            if sha not in shared:
                data = worker.fmu_bytes(path, sha)
                shared[sha] = share(data) if share else data
        return {sha: shared[sha] for spec in chunk for _, sha, _ in spec.shipped}

    def submit():
        for chunk in todo:
            try:
                running[executor.submit(engine.work, chunk, blobs(chunk))] = chunk
            except Exception as error:  # a pool a dead worker broke refuses new runs
                _raise_for_worker(error, stop, _names(chunk))
            if sum(map(len, running.values())) >= engine.window:
                return

    try:
        submit()
        while running:
            finished, _ = concurrent.futures.wait(list(running), timeout=0.1,
                                                  return_when=concurrent.futures.FIRST_COMPLETED)
            failure = None
            for future in [f for f in running if f in finished]:  # in the order submitted
                chunk = running.pop(future)
                try:
                    outcomes = _outcomes(chunk, future, stop)
                except BaseException as error:  # as below
                    failure = failure or error
                    continue
                for spec, outcome in zip(chunk, outcomes):
                    try:
                        done.append(keep(spec, outcome) if keep else _store(spec, outcome, tolerate))
                    except BaseException as error:  # the runs that finished beside it are written first
                        failure = failure or error
                        continue
                    if progress:
                        progress(done[-1])
            if failure:
                raise failure
            if finished:
                submit()
            if stop:
                stop.raise_if_set()
            dead = lost() if lost else None
            if dead:
                going = [s.name for chunk in running.values() for s in chunk]
                named = ", ".join(going[:4]) + (f" and {len(going) - 4} more" if len(going) > 4 else "")
                raise WorkerLost(f"a worker process died ({dead}) under one of the runs {named}; the runs "
                                 f"finished before are kept, and the same command again does the rest")
    except BaseException:
        if abort:
            abort()
        for future in running:  # start no further runs
            future.cancel()
        raise
    return done


def _chunks(specs, size):
    """Tuples of ``size`` specs (the last may be shorter), taken from ``specs`` as they are asked for."""
    todo = iter(specs)
    while chunk := tuple(spec for _, spec in zip(range(size), todo)):
        yield chunk


def _names(chunk):
    return chunk[0].name if len(chunk) == 1 else f"{chunk[0].name} (and {len(chunk) - 1} more of its chunk)"


def _outcomes(chunk, future, stop):
    """A finished task's outcome per spec; a stop signal comes first, a dead worker is WorkerLost.

    A FlexcosimError that ended the whole task is the outcome of each of its runs.
    """
    try:
        outcomes = future.result()
    except Exception as error:
        try:
            _raise_for_worker(error, stop, _names(chunk))
        except FlexcosimError as failure:
            if isinstance(failure, WorkerLost):
                raise
            return [failure] * len(chunk)
    if len(outcomes) != len(chunk):
        raise ValueError(f"an engine gave {len(outcomes)} outcomes for {len(chunk)} runs")
    return outcomes


def _store(spec, outcome, tolerate):
    """Write a run's outcome (on the client) and give its ``(name, status, metrics)``."""
    try:
        if isinstance(outcome, BaseException):
            raise outcome
        res, failures = outcome
        if tolerate and failures:
            raise FlexcosimError("; ".join(f"{what}: {why}" for what, why in failures.items()))
        runs.save(res, spec.out_dir, spec.key, failures, spec.table, spec.table_format)
    except WorkerLost:
        raise  # not the run's fault, and the pool is gone: no run after it could go on
    except FlexcosimError as error:
        if not tolerate:
            raise
        return spec.name, f"failed: {_one_line(error)}", {}
    return spec.name, res.status, res.info["metrics"]


def _raise_for_worker(error, stop, name):
    """Raise what an executor's ``error`` for run ``name`` means: a stop signal first, then a dead worker.

    A signal sent to the whole process group also ends a worker waiting
    between runs: that broken pool is part of the interrupt. A pool broken by a
    dead worker otherwise (SIGKILL, out of memory), or a Dask task whose
    workers kept dying (``KilledWorker``), is :class:`WorkerLost`; any other
    error is re-raised as it is.
    """
    if stop:
        stop.raise_if_set()
    if isinstance(error, concurrent.futures.process.BrokenProcessPool) or type(error).__name__ == "KilledWorker":
        raise WorkerLost(f"run {name}: its worker process died ({type(error).__name__}: {_one_line(error)}); "
                         f"the runs finished before it are kept, and the same command again does the rest") from None
    raise error


def _one_line(error):
    return " ".join(str(error).split())


def backend_for(pending, specs, jobs, cluster, scheduler, executor):
    """The backend for runs to do, opened before anything is written (a scheduler always is, to check it).

    Parameters
    ----------
    pending : sized
        The runs to do.
    specs : iterable of RunSpec
        Every run (their models are checked on a scheduler's workers).
    jobs, cluster, scheduler, executor
        As :func:`orchestrator.execution.executors.open_backend`.

    Returns
    -------
    Backend
        One that runs nothing when nothing is to run.

    Raises
    ------
    FlexcosimError
        As :func:`orchestrator.execution.executors.open_backend`.
    """
    executors.check_choice(jobs, cluster, scheduler, executor)
    if not pending and scheduler is None:
        return executors.Backend(None, "")
    return executors.open_backend(jobs, cluster, scheduler, executor, models=models_of(specs))


def models_of(specs):
    """``(model, fmi_version, digest)`` of flexcosim's own models that the specs use.

    Parameters
    ----------
    specs : iterable of RunSpec

    Returns
    -------
    list of tuple
        Each distinct triple once, for :func:`orchestrator.execution.executors.open_backend`.
    """
    found = set()
    for spec in specs:
        point = validate(spec.raw, spec.source)
        for name, digest in zip(point.names, spec.digests):
            if not point.component(name).fmu.endswith(".fmu"):
                found.add((point.component(name).fmu, point.fmi_version, digest))
    return sorted(found)


def prepare(out_dir, points, fmu_dir):
    """Before the workers start: the leftovers of killed processes removed, flexcosim's FMUs built.

    Parameters
    ----------
    out_dir : path-like
        The output folder (it exists).
    points : iterable of Scenario
        The runs' scenarios; their FMUs are built once per set.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.

    Raises
    ------
    ScenarioError
        A foreign FMU file does not exist.
    BuildError
        A build failed.
    """
    remove_leftovers(out_dir)
    for point in {(tuple(c.fmu for _, c in p.components), p.fmi_version): p for p in points}.values():
        fmu_files(point, fmu_dir)  # build once per set of FMUs, before the workers start


def run_all(pending, backend, label, stop, total=None, tolerate=False, engine=engines.FMU):
    """:func:`execute` on a backend with a progress bar of runs; the backend's workers are killed on an early end.

    Parameters
    ----------
    pending : iterable of RunSpec
        The runs to do (an iterator is consumed as they go).
    backend : Backend
        Where to run them (:func:`orchestrator.execution.executors.open_backend`).
    label : str
        The progress bar's label.
    stop : StopRequest
        Looked at while the runs go.
    total : int, optional
        The number of runs, when ``pending`` has no length.
    tolerate : bool
        As :func:`execute`.
    engine : engine
        As :func:`execute`.

    Returns
    -------
    list of tuple
        As :func:`execute`.
    """
    from tqdm import tqdm

    total = len(pending) if total is None else total
    if not total:
        return []
    with tqdm(total=total, desc=label, unit="run") as bar:
        return execute(pending, backend.executor, lambda _: bar.update(), stop, backend.abort, backend.share,
                       tolerate, backend.lost, engine)
