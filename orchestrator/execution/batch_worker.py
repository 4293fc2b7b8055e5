"""What a worker does with a chunk of runs on the batch engine: resolve them, run them together, return their data.

As :mod:`orchestrator.execution.worker` does for one FMU run, a chunk reads no
file of the client's and writes none: each spec is validated and resolved
here, its models checked to be those the client planned with (the digest of
this worker's sources), and the runs that share a schedule go through
:func:`orchestrator.batch.runs.simulate` together. A run that its scenario
or this worker refuses gets its error as its outcome; the others run.
"""
import functools
import socket

from .. import registry
from ..batch import runs as batch_runs
from ..batch.support import refusal
from ..cosim.resolve import resolve
from ..cosim.scenario import validate
from ..errors import FlexcosimError
from ..fmu.bundle import source_digest


@functools.lru_cache(maxsize=64)
def _digest(model, fmi):
    return source_digest(model, fmi)


def _own_models(resolved, digests):
    """The run with each ``.fmu`` component whose planned digest is one of this worker's models as that model.

    The client plans with an FMU file's own digest; a build of flexcosim's sources carries the
    digest those sources give (so an SSP archive's FMUs run here without their files).
    """
    scenario, raw = resolved.scenario, None
    for name, digest in zip(scenario.names, digests):
        if resolved.component(name).model is None and digest:
            model = next((m for m in registry.MODELS if _digest(m, scenario.fmi_version) == digest), None)
            if model:
                raw = raw or {k: dict(v) if isinstance(v, dict) else v for k, v in scenario.raw.items()}
                raw[name]["fmu"] = model
    return resolved if raw is None else resolve(validate(raw, scenario.source))


def _resolved(spec):
    """A spec's run, resolved and checked; FlexcosimError if it cannot run here."""
    resolved = _own_models(resolve(validate(spec.raw, spec.source)), spec.digests)
    why = refusal(resolved)
    if why:
        raise FlexcosimError(f"{spec.source}: the batch engine does not run it: {why}")
    scenario = resolved.scenario
    for name, planned in zip(scenario.names, spec.digests):
        model = resolved.component(name).model.name
        own = _digest(model, scenario.fmi_version)
        if planned and own != planned:
            raise FlexcosimError(f"worker {socket.gethostname()}: its flexcosim has {model} (FMI "
                                 f"{scenario.fmi_version}) with digest {own}, the client planned with {planned}: "
                                 f"install the same flexcosim on the client and the workers")
    return resolved


def work(chunk, threads=1):
    """The outcomes of a chunk of specs on the batch engine, in order.

    Parameters
    ----------
    chunk : sequence of RunSpec
    threads : int
        The compiled loop's threads in this process.

    Returns
    -------
    list
        Per spec: ``(results, failures)`` (failures empty: the metrics are the loop's), or the
        :class:`~orchestrator.errors.FlexcosimError` that refused it.
    """
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    outcomes, groups = [None] * len(chunk), {}
    for k, spec in enumerate(chunk):
        try:
            resolved = _resolved(spec)
        except FlexcosimError as error:
            outcomes[k] = error
            continue
        groups.setdefault(batch_runs.schedule_key(resolved), []).append((k, resolved))
    for members in groups.values():
        kept = [i for i, (k, _) in enumerate(members) if chunk[k].table]
        for (k, _), res in zip(members, batch_runs.simulate([r for _, r in members], tables=kept)):
            if not chunk[k].table:
                res.table = None
            outcomes[k] = (res, {})
    return outcomes
