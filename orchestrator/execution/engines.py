"""Engines: what turns a chunk of run specs into their results, in a worker, anywhere.

The executor seam (:func:`orchestrator.execution.execute.execute`) submits
one task per chunk: ``engine.work(chunk, blobs)``, which gives one outcome per
spec of the chunk, in order: ``(results, failures)`` as
:func:`orchestrator.execution.worker.work` returns them, or the
:class:`~orchestrator.errors.FlexcosimError` that ended that run alone. An
error that ends the whole task (a stop signal, a dead worker) is raised.

:data:`FMU` runs each spec as an FMU co-simulation, one per task.
"""
import dataclasses

from . import worker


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


#: The default engine.
FMU = FmuEngine()
