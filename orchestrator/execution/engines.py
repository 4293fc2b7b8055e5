"""Engines: what turns a chunk of run specs into their results, in a worker, anywhere.

The executor seam (:func:`orchestrator.execution.execute.execute`) submits
one task per chunk: ``engine.work(chunk, blobs)``, which gives one outcome per
spec of the chunk, in order: ``(results, failures)`` as
:func:`orchestrator.execution.worker.work` returns them, or the
:class:`~orchestrator.errors.FlexcosimError` that ended that run alone. An
error that ends the whole task (a stop signal, a dead worker) is raised.

:data:`FMU` runs each spec as an FMU co-simulation, one per task;
:class:`BatchEngine` runs chunks of flexcosim's own models on the batch engine
(:mod:`orchestrator.batch`), the FMUs' equations compiled.
"""
import dataclasses
import math

from ..batch.support import refusal
from ..cosim.resolve import with_own_models
from ..errors import FlexcosimError
from . import batch_worker, worker

#: What ``--engine`` takes.
CHOICES = ("auto", "batch", "fmu")


@dataclasses.dataclass(frozen=True)
class FmuEngine:
    """The FMU co-simulation: one run per task, through fmpy and the FMUs (:func:`orchestrator.execution.worker.work`).

    Attributes
    ----------
    name : str
        What the JSON and the report call it.
    chunk_size : int
        Runs per task.
    window : int
        Runs submitted ahead of those finished: what an executor holds at once, whatever the study's size.
    """

    name: str = "fmu"
    chunk_size: int = 1
    window: int = 256

    def work(self, chunk, blobs):
        """The outcomes of a chunk of specs, in order.

        Parameters
        ----------
        chunk : tuple of RunSpec
        blobs : dict
            SHA-256 -> bytes of the foreign FMUs the chunk names.

        Returns
        -------
        list of tuple
            ``(results, failures)`` per spec.

        Raises
        ------
        FlexcosimError
            A run's scenario or FMU problem; with one run per task, it is that run's.
        Interrupted
            A stop signal reached this worker.
        """
        return [worker.work(spec, blobs) for spec in chunk]


@dataclasses.dataclass(frozen=True)
class BatchEngine:
    """The batch engine: many runs per task, compiled (:func:`orchestrator.execution.batch_worker.work`).

    Attributes
    ----------
    name : str
    chunk_size : int
        Runs per task: the unit of resume (a study interrupted keeps its finished chunks).
    window : int
        Runs submitted ahead of those finished.
    threads : int
        The compiled loop's threads in each worker.
    """

    name: str = "batch"
    chunk_size: int = 256
    window: int = 1024
    threads: int = 1

    def work(self, chunk, blobs):
        """The outcomes of a chunk of specs, in order (``blobs`` unused: the batch runs no FMU file).

        Parameters
        ----------
        chunk : tuple of RunSpec
        blobs : dict

        Returns
        -------
        list
            As :func:`orchestrator.execution.batch_worker.work`.
        """
        return batch_worker.work(chunk, self.threads)


#: The default engine.
FMU = FmuEngine()


#: The batch engine as studies use it.
BATCH = BatchEngine()


@dataclasses.dataclass(frozen=True)
class Choice:
    """The engine a study runs on, and why.

    Attributes
    ----------
    engine : FmuEngine or BatchEngine
    why : str
        One sentence for the study's JSON and report.
    """

    engine: object
    why: str

    @property
    def name(self):
        """``"batch"`` or ``"fmu"``."""
        return self.engine.name


def choose(points, requested="auto"):
    """The engine for a study's runs: ``--engine auto`` takes the batch engine wherever every run allows it.

    Parameters
    ----------
    points : iterable of Resolved
        The study's runs (a Monte Carlo study gives one: its samples differ in numbers only).
    requested : {"auto", "batch", "fmu"}

    Returns
    -------
    Choice

    Raises
    ------
    FlexcosimError
        An unknown choice, or ``"batch"`` for a run that the batch engine does not run (the message
        names the run and why).
    """
    if requested not in CHOICES:
        raise FlexcosimError(f"engine {requested!r}: expected one of {', '.join(CHOICES)}")
    if requested == "fmu":
        return Choice(FMU, "asked for (--engine fmu)")
    for point in points:
        why = refusal(with_own_models(point))
        if why:
            if requested == "batch":
                raise FlexcosimError(f"{point.scenario.source}: --engine batch: {why}; run it with --engine fmu")
            return Choice(FMU, f"the batch engine does not run it: {why}")
    if requested == "batch":
        return Choice(BATCH, "asked for (--engine batch)")
    return Choice(BATCH, "every run is of flexcosim's own models, which the batch engine runs on the FMUs' "
                         "equations, compiled")


def sized(engine, runs, workers=None, tables=False):
    """The engine with chunks that keep ``workers`` busy: about four chunks each, at most ``chunk_size`` runs.

    Parameters
    ----------
    engine : FmuEngine or BatchEngine
    runs : int
        The runs to do.
    workers : int, optional
        The executor's workers (default 2).
    tables : bool
        The runs keep their tables: a chunk holds all of them at once, so chunks stay small (16 runs).

    Returns
    -------
    FmuEngine or BatchEngine
        ``engine`` itself, unless it is the batch engine.
    """
    if engine.name != "batch":
        return engine
    workers = workers or 2
    size = max(1, min(16 if tables else engine.chunk_size, math.ceil(runs / (4 * workers))))
    return dataclasses.replace(engine, chunk_size=size, window=max(engine.window, 2 * workers * size))
