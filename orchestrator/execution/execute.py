"""The client's side of the executor seam: run specs on any executor, and write each run's files here.

:func:`execute` submits :class:`~orchestrator.execution.runspecs.RunSpec` s to
any :class:`concurrent.futures.Executor`, and writes each run's files here as
its data arrive: workers (:mod:`orchestrator.execution.worker`) write nothing.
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
from . import executors, worker

#: Runs submitted ahead of those finished: what an executor holds at once, whatever the sweep's size.
WINDOW = 256


def execute(specs, executor, progress=None, stop=None, abort=None, share=None, tolerate=False, lost=None):
    """Run specs on an executor; write each run's files on this side as its data arrive.

    A worker writes nothing (:func:`orchestrator.execution.worker.work`); it
    builds the FMUs it lacks, so build them here first (:func:`sweep` does).
    At most :data:`WINDOW` runs are submitted ahead of those finished, and a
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
        Called with each result as it arrives.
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

    Returns
    -------
    list of tuple
        ``(name, status, metrics)`` per run, in the order the runs finished.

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
    todo, running, done, shared = iter(specs), {}, [], {}

    def blobs(spec):
        for _, sha, path in spec.shipped:
            if sha not in shared:
                data = worker.fmu_bytes(path, sha)
                shared[sha] = share(data) if share else data
        return {sha: shared[sha] for _, sha, _ in spec.shipped}

    def submit():
        for spec in todo:
            try:
                running[executor.submit(worker.work, spec, blobs(spec))] = spec
            except Exception as error:  # a pool a dead worker broke refuses new runs
                _raise_for_worker(error, stop, spec.name)
            if len(running) >= WINDOW:
                return

    try:
        submit()
        while running:
            finished, _ = concurrent.futures.wait(list(running), timeout=0.1,
                                                  return_when=concurrent.futures.FIRST_COMPLETED)
            failure = None
            for future in [f for f in running if f in finished]:  # in the order submitted
                try:
                    done.append(_store(running.pop(future), future, tolerate, stop))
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
                going = [s.name for s in running.values()]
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


def _store(spec, future, tolerate, stop=None):
    """Write a finished future's run (on the client) and give its ``(name, status, metrics)``."""
    try:
        res, failures = _outcome(spec, future, stop)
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


def _outcome(spec, future, stop):
    """A finished future's ``(results, failures)``; a stop signal comes first, a dead worker is WorkerLost."""
    try:
        return future.result()
    except Exception as error:
        _raise_for_worker(error, stop, spec.name)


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


def run_all(pending, backend, label, stop, total=None, tolerate=False):
    """:func:`execute` on a backend with a progress bar; the backend's workers are killed on an early end.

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
                       tolerate, backend.lost)
