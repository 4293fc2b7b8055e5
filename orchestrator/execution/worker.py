"""What a sweep's worker does, on this machine or another: make the run's FMUs local, simulate, return data.

A worker (a local process, a thread, a Dask worker anywhere) gets a
:class:`~orchestrator.execution.runspecs.RunSpec` and the bytes of the foreign
FMUs the run names, and reads no file of the client's. It writes no result
either: it returns the run's :class:`~orchestrator.cosim.results.Results`
(the table, or None where only the metrics are kept) with its metrics, and the
client writes the files (:func:`orchestrator.cosim.runs.save`).

Where the FMUs come from:

- flexcosim's own models: the FMU in the spec's ``fmu_dir`` if it is there and
  carries the digest the client planned with (on the client's machine, the
  client built it); otherwise the worker builds the model from its own
  installed sources into its cache folder, once, under a file lock. A worker
  whose sources give another digest is refused with a clear error: its runs
  would not be the ones the keys name.
- a foreign ``.fmu`` named by the scenario: its bytes travel with the task and
  are stored in the cache under their SHA-256.

The cache folder is :func:`orchestrator.storage.cache_dir`: ``$FLEXCOSIM_CACHE``, else
``<tmp>/flexcosim-cache-<user>``.
"""
import contextlib
import hashlib
import os
import signal
import socket
from pathlib import Path

from ..cosim import interrupts, runs
from ..cosim.resolve import resolve
from ..cosim.scenario import validate
from ..errors import FlexcosimError
from ..fmu.build import build_all
from ..fmu.bundle import built_digest, source_digest
from ..storage import cache_dir, store_once



def fmu_bytes(path, sha256):
    """The bytes of a foreign FMU to ship to the workers, checked against the digest the plan recorded.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file on the client.
    sha256 : str
        Its SHA-256 when the sweep was planned.

    Returns
    -------
    bytes

    Raises
    ------
    FlexcosimError
        The file cannot be read, or it changed since the plan.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise FlexcosimError(f"cannot read the FMU {path}: {error.strerror or error}") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise FlexcosimError(f"{path} changed while the sweep ran; run it again")
    return data


@contextlib.contextmanager
def _locked(folder):
    """An exclusive lock on ``folder/.lock`` (no lock where fcntl is missing)."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # not POSIX: the build's own rename keeps each file whole
        yield
        return
    with open(folder / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _own_model(scenario, model, expected, fmu_dir):
    """The path of one of flexcosim's models with digest ``expected``: the client's build, or the cache's."""
    given = scenario.model_dir(fmu_dir) / f"{model}.fmu"
    if built_digest(given) == expected:
        return given
    own = source_digest(model, scenario.fmi_version)
    if own != expected:
        raise FlexcosimError(f"worker {socket.gethostname()}: its flexcosim builds {model} (FMI "
                             f"{scenario.fmi_version}) with digest {own}, the client planned with {expected}: "
                             f"install the same flexcosim on the client and the workers")
    folder = scenario.model_dir(cache_dir() / "fmus")
    with _locked(folder):
        return build_all(folder, fmi=scenario.fmi_version, models=[model])[model]


def _shipped(data, sha256):
    """The path of a foreign FMU received as bytes, stored once in the cache under its SHA-256."""
    if hashlib.sha256(data).hexdigest() != sha256:
        raise FlexcosimError(f"worker {socket.gethostname()}: an FMU arrived damaged (its SHA-256 differs)")
    return store_once(cache_dir() / "shipped" / f"{sha256}.fmu", data)


def local_fmus(scenario, spec, blobs):
    """Component name -> an ``.fmu`` file on this machine, for every component of a run.

    Parameters
    ----------
    scenario : Scenario
        The run's validated scenario.
    spec : RunSpec
        Its ``digests`` (what the client planned with), ``shipped`` and ``fmu_dir``.
    blobs : dict
        SHA-256 -> bytes of each foreign FMU in ``spec.shipped``.

    Returns
    -------
    dict
        Component name -> :class:`pathlib.Path`.

    Raises
    ------
    FlexcosimError
        This worker's flexcosim builds a model with another digest, a foreign FMU is missing from
        ``blobs`` or damaged, or a build fails.
    """
    shipped = {name: sha for name, sha, _ in spec.shipped}
    paths = {}
    for name, expected in zip(scenario.names, spec.digests):
        if name in shipped:
            if shipped[name] not in blobs:
                raise FlexcosimError(f"{spec.source}: {name}.fmu: the FMU's bytes were not sent with the run")
            paths[name] = _shipped(blobs[shipped[name]], shipped[name])
        else:
            paths[name] = _own_model(scenario, scenario.component(name).fmu, expected, spec.fmu_dir)
    return paths


def forward_sigterm():
    """In a local worker process: a SIGTERM that finds it between runs is sent on to the sweep, its parent.

    By default the signal would end the process, which its pool reports as a
    dead worker; a worker may also get no further run to stop. During a run
    :func:`work` takes the signal itself and returns :class:`Interrupted`, so
    a SIGTERM to a worker stops the sweep either way. A worker whose sweep is
    gone (adopted by init or a subreaper, such as a session manager) ends as
    the signal's default would: the signal must never reach whoever adopted it.
    """
    sweep = os.getppid()

    def forward(signum, frame):
        if os.getppid() == sweep:
            os.kill(sweep, signum)
        else:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    signal.signal(signal.SIGTERM, forward)


def work(spec, blobs=None):
    """Run one spec and return its data: what a sweep's executor runs, anywhere.

    Parameters
    ----------
    spec : RunSpec
        The run, in plain values.
    blobs : dict, optional
        SHA-256 -> bytes of the foreign FMUs it names (:func:`fmu_bytes`).

    Returns
    -------
    results : Results
        The run with ``info["metrics"]``; its ``table`` is None unless ``spec.table``.
    failures : dict
        What failed after the simulation, by name (:func:`orchestrator.cosim.runs.measure`).

    Raises
    ------
    FlexcosimError
        A scenario or FMU problem (as :func:`local_fmus` and :func:`orchestrator.cosim.runs.simulate`).
    Interrupted
        A stop signal reached this worker process during the simulation.
    """
    scenario = validate(spec.raw, spec.source)
    paths = local_fmus(scenario, spec, blobs or {})
    resolved = resolve(scenario)
    with interrupts.deferred() as stop:  # in a worker process's main thread; a thread has no signals
        res = runs.simulate(resolved, stop=stop, paths=paths)
        failures = runs.measure(res, resolved)
    if not spec.table:
        res.table = None  # only the metrics travel back
    return res, failures


def probe(models):
    """The digests this worker's flexcosim gives models: checked before a cluster is used.

    Parameters
    ----------
    models : iterable of tuple
        ``(model, fmi_version)`` pairs.

    Returns
    -------
    dict
        ``(model, fmi_version)`` -> digest (:func:`orchestrator.fmu.bundle.source_digest`).

    Raises
    ------
    BuildError
        The worker's FMU sources are incomplete, or its FMI runtime is missing.
    """
    return {(model, fmi): source_digest(model, fmi) for model, fmi in models}
