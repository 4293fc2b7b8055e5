"""Run specifications and the client's side of the executor seam.

A :class:`RunSpec` holds everything a worker anywhere needs for one run, in
plain values; :class:`Planner` makes them and tells a finished run (its files
carry the run's key) from one to do. :func:`execute` submits specs to any
:class:`concurrent.futures.Executor`, and writes each run's files here as its
data arrive: workers (:mod:`orchestrator.experiments.worker`) write nothing.
Sweeps (:mod:`orchestrator.experiments.sweeps`) and Monte Carlo studies
(:mod:`orchestrator.experiments.montecarlo`) share all of this.
"""
import concurrent.futures
import concurrent.futures.process
import dataclasses
import json
from pathlib import Path

from . import executors, metrics, runs, worker
from .runs import fmu_digests, spec_hash
from ..cosim.results import file_digest, read, remove_leftovers
from ..cosim.scenario import validate
from ..cosim.system import fmu_files
from ..errors import FlexcosimError, WorkerLost

#: Runs submitted ahead of those finished: what an executor holds at once, whatever the sweep's size.
WINDOW = 256


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep, in plain values that a worker anywhere can use.

    Attributes
    ----------
    name : str
        The run's name, ``<sweep name>-<index>``: the stem of its files.
    values : dict
        Swept key -> this run's value.
    raw : dict
        The run's raw scenario (the sweep applied).
    source : str
        Its source for messages, ``<file> [sweep run i]``.
    out_dir, fmu_dir : str
        Absolute paths of the output folder (the client writes there) and of the FMU folder
        (a worker uses its FMUs when they carry ``digests``, and builds its own otherwise).
    key : str
        :func:`orchestrator.experiments.runs.spec_hash` of the run.
    digests : tuple of str
        Each component's FMU digest that ``key`` was made with, in the scenario's order.
    shipped : tuple of tuple
        ``(component, sha256, path on the client)`` of each foreign ``.fmu``: its bytes go with the run.
    table : bool
        Keep the run's table; False keeps its JSON (status, metrics) only.
    table_format : str
        The table's format: ``"csv"`` (``<name>.csv``) or ``"parquet"`` (``<name>.parquet``).
    """

    name: str
    values: dict
    raw: dict
    source: str
    out_dir: str
    fmu_dir: str
    key: str
    digests: tuple = ()
    shipped: tuple = ()
    table: bool = True
    table_format: str = "csv"


class Planner:
    """Makes the :class:`RunSpec` of resolved runs, hashing each set of FMUs once.

    Parameters
    ----------
    out_dir, fmu_dir : path-like
        The output folder and the FMU folder (made absolute).
    table : bool
        The specs' ``table``.
    table_format : str
        The specs' ``table_format``.
    """

    def __init__(self, out_dir, fmu_dir, table=True, table_format="csv"):
        self.out_dir, self.fmu_dir = Path(out_dir).absolute(), Path(fmu_dir).absolute()
        self.table, self.table_format, self._digests, self._shas = table, table_format, {}, {}

    def spec(self, resolved, values):
        """The spec of one resolved run.

        Parameters
        ----------
        resolved : Resolved
            The run's resolved scenario (its name names the run's files).
        values : dict
            What this run varies: dotted key -> value.

        Returns
        -------
        RunSpec

        Raises
        ------
        BuildError
            The FMU sources are incomplete or the FMI runtime is missing.
        """
        point = resolved.scenario
        fmus = tuple(point.fmu_path(name, self.fmu_dir) for name in point.names)
        if fmus not in self._digests:  # hashing the sources takes ~10 ms: once per set of FMUs
            self._digests[fmus] = fmu_digests(point, self.fmu_dir)
        digests = self._digests[fmus]
        shipped = tuple((name, self._sha(path), str(path)) for name, path in zip(point.names, fmus)
                        if point.component(name).fmu.endswith(".fmu"))
        return RunSpec(point.name, values, point.raw, point.source, str(self.out_dir), str(self.fmu_dir),
                       spec_hash(point, self.fmu_dir, digests), digests, shipped, self.table, self.table_format)

    def _sha(self, path):
        if path not in self._shas:  # a missing file is reported when the sweep checks its FMUs
            self._shas[path] = file_digest(path) if Path(path).is_file() else ""
        return self._shas[path]

    def finished(self, resolved, spec):
        """``(status, metrics)`` of a run whose files carry its key, else None.

        Parameters
        ----------
        resolved : Resolved
            The run's resolved scenario.
        spec : RunSpec
            Its spec (:meth:`spec`).

        Returns
        -------
        tuple or None
            With a table, the table of the spec's format must be the one the JSON describes,
            and the metrics are recomputed from it; without, they are read from the JSON.
        """
        return _finished(resolved, self.out_dir, spec.key, spec.table, spec.table_format)


def _finished(resolved, out_dir, key, table=True, table_format="csv"):
    """``(status, metrics)`` of the run's files if they carry ``key``, metrics recomputed; else None."""
    meta = Path(out_dir) / f"{resolved.scenario.name}.json"
    try:
        data = json.loads(meta.read_text())
        if data.get("spec_hash") != key:
            return None
        if not table and not data["postprocess_failures"]:  # the metrics as written, non-finite ones restored
            found = dict(data["metrics"])
            found.update((k.removeprefix("metrics."), float(v)) for k, v in data["non_finite"].items()
                         if k.startswith("metrics."))
            return data["status"], found
        res = read(meta.with_suffix(f".{table_format}"), verify=True)  # one cut short or replaced is not finished
        return res.status, metrics.compute(res, res.info["q_ref"], resolved.controller_model)
    except (OSError, ValueError, KeyError, AttributeError, TypeError):  # anything else than our own files
        return None


def execute(specs, executor, progress=None, stop=None, abort=None, share=None, tolerate=False, lost=None):
    """Run specs on an executor; write each run's files on this side as its data arrive.

    A worker writes nothing (:func:`orchestrator.experiments.worker.work`); it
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
        (:meth:`orchestrator.experiments.executors.Backend.share`); default: the bytes.
    tolerate : bool
        A run that fails (a FlexcosimError, or metrics that fail) gives the status
        ``"failed: <reason>"`` and no files, instead of ending the sweep.
    lost : callable, optional
        ``lost() -> str or None``, looked at every 0.1 s: a worker that died
        (:attr:`orchestrator.experiments.executors.Backend.lost`).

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
        As :func:`orchestrator.experiments.executors.open_backend`.

    Returns
    -------
    Backend
        One that runs nothing when nothing is to run.

    Raises
    ------
    FlexcosimError
        As :func:`orchestrator.experiments.executors.open_backend`.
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
        Each distinct triple once, for :func:`orchestrator.experiments.executors.open_backend`.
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
        Where to run them (:func:`orchestrator.experiments.executors.open_backend`).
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
