"""One scenario run end to end (table, metrics, figures) and the key that identifies it.

:func:`simulate` runs the co-simulation and writes nothing; :func:`measure`
adds its metrics; :func:`save` writes a run simulated elsewhere (a sweep's
worker); :func:`run` does all of it for one run, figures included, as
``flexcosim run`` does. The figures are drawn by the layer above
(:class:`orchestrator.presentation.figures.Figures`), passed in as ``figures``.
"""
import hashlib
import json
from pathlib import Path

from . import interrupts, master, metrics, provenance, results
from ..errors import PostprocessError
from ..fmu.bundle import built_digest, source_digest
from ..storage import file_digest, portable, remove_leftovers
from .system import declared_set_point, open_system


def fmu_digests(scenario, fmu_dir):
    """The digests of the FMUs a run of ``scenario`` uses, known before anything is built.

    A run builds flexcosim's own models from the installed sources first, so
    theirs is the digest of those sources; a foreign ``.fmu`` keeps the digest
    it carries.

    Parameters
    ----------
    scenario : Scenario
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.

    Returns
    -------
    tuple of str
        Each component's digest, in the scenario's order ("" for a foreign FMU that carries none).

    Raises
    ------
    BuildError
        The FMU sources are incomplete or the FMI runtime is not installed.
    """
    return tuple(_digest(scenario, name, fmu_dir) for name in scenario.names)


def _digest(scenario, role, fmu_dir):
    fmu = scenario.component(role).fmu
    if fmu.endswith(".fmu"):  # foreign: flexcosim does not build it; its bytes name it
        path = scenario.fmu_path(role, fmu_dir)
        return built_digest(path) or (file_digest(path) if path.is_file() else "")
    return source_digest(fmu, scenario.fmi_version)


def spec_hash(scenario, fmu_dir, digests=None):
    """Hash of everything that determines a run's table: its raw scenario and its FMUs' digests.

    Parameters
    ----------
    scenario : Scenario
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.
    digests : tuple of str, optional
        :func:`fmu_digests` of the scenario, when the caller already has them.

    Returns
    -------
    str
        16 hexadecimal digits.

    Raises
    ------
    BuildError
        As :func:`fmu_digests`.
    """
    digests = fmu_digests(scenario, fmu_dir) if digests is None else digests
    text = json.dumps([portable(scenario.raw), list(digests)], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def measure(res, resolved):
    """The metrics of a simulated run, into ``res.info["metrics"]``; what failed, by name.

    Parameters
    ----------
    res : Results
        As :func:`simulate` returns it (``info["q_ref"]`` set).
    resolved : Resolved
        The run's resolved scenario (its controller model says which states to check).

    Returns
    -------
    dict
        ``{"metrics": "<error type>: <message>"}`` if the metrics failed (they are then ``{}``), else empty.
    """
    try:
        res.info["metrics"] = metrics.compute(res, res.info["q_ref"], resolved.controller_model)
    except Exception as error:  # noqa: BLE001 - reported by name, with the data kept
        res.info["metrics"] = {}
        return {"metrics": f"{type(error).__name__}: {error}"}
    return {}


def _failed(name, out_dir, failures):
    lines = [f"{what}: {why}" for what, why in failures.items()]
    return PostprocessError("\n  ".join([f"{name}: the results are written to {out_dir}, but these failed:"] + lines))


def simulate(resolved, fmu_dir="build/fmus", stop=None, paths=None):
    """The co-simulation of a resolved scenario, with nothing written.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built there if missing); unused with ``paths``.
    stop : StopRequest, optional
        Looked at between samples (:func:`orchestrator.cosim.interrupts.deferred`).
    paths : dict, optional
        Component name -> ``.fmu`` file, instead of those of ``fmu_dir`` and the scenario's paths.

    Returns
    -------
    Results
        With ``info["q_ref"]``, the set point the metrics measure against, and the run's provenance
        (:func:`orchestrator.cosim.provenance.describe`).

    Raises
    ------
    FlexcosimError
        A scenario or FMU problem.
    Interrupted
        ``stop`` was set during the simulation.
    """
    with open_system(resolved, fmu_dir, paths) as system:
        res = master.run(system, resolved.scenario, stop)
        res.info["q_ref"] = resolved.set_point or declared_set_point(system.controller)
        res.info.update(provenance.describe(resolved, system))
    return res


def save(res, out_dir, key, failures=None, table=True, table_format="csv"):
    """Write a run simulated elsewhere (a sweep's worker) as :func:`run` writes its own, atomically.

    Parameters
    ----------
    res : Results
        The run, its metrics in ``info["metrics"]`` (:func:`measure`); ``table`` None when not kept.
    out_dir : path-like
        The output folder (it exists).
    key : str
        The run's key (:func:`spec_hash`), recorded as ``spec_hash`` in the JSON.
    failures : dict, optional
        What failed after the simulation, by name (:func:`measure`); recorded, then raised.
    table : bool
        Write the table and then ``<name>.json``; False writes the JSON only (status and metrics).
    table_format : {"csv", "parquet"}
        The table's format: ``<name>.csv`` or ``<name>.parquet``.

    Raises
    ------
    FlexcosimError
        The folder cannot be written.
    PostprocessError
        ``failures`` is not empty (the files are written).
    """
    failures = failures or {}
    res.info["spec_hash"] = key
    res.info["postprocess_failures"] = sorted(failures)
    if table:
        results.write(res, out_dir, table_format)
    else:
        results.write_meta(res, out_dir)
    if failures:
        raise _failed(res.name, out_dir, failures)


def run(resolved, out_dir, fmu_dir="build/fmus", figures=None, table_format="csv", simulator=None):
    """Run one scenario end to end: the co-simulation, its files, its metrics and figures.

    The table and the JSON are written as soon as the simulation ends, so that a
    metric or a figure that fails afterwards loses nothing; the JSON is then
    rewritten with the metrics and what failed. SIGINT and SIGTERM stop the
    simulation between samples, and nothing is written then; one that comes
    after the simulation takes effect when the run's files are complete.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved (:func:`orchestrator.cosim.resolve.resolve`).
    out_dir : path-like
        Folder for the table, ``<name>.units.json``, ``<name>.json`` and the figures (created if missing).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.
    figures : Figures, optional
        Draws the run's figures into ``out_dir`` (:meth:`orchestrator.presentation.figures.Figures.run`);
        None draws none.
    table_format : {"csv", "parquet"}
        The table's format: ``<name>.csv`` or ``<name>.parquet`` (:func:`orchestrator.cosim.results.write`).
    simulator : callable, optional
        ``simulator(resolved, fmu_dir, stop) -> Results`` in place of :func:`simulate` (the batch
        engine's, :func:`orchestrator.batch.runs.simulate_one`).

    Returns
    -------
    results : Results
    metrics : dict

    Raises
    ------
    FlexcosimError
        A scenario, FMU or output-folder problem, before anything is written.
    PostprocessError
        The data are written, but a metric or a figure failed (each named).
    Interrupted
        A stop signal arrived during the simulation; nothing was written.
    """
    results.check_format(table_format)
    scenario = resolved.scenario
    created = not Path(out_dir).exists()
    out_dir = results.ensure_folder(out_dir)  # an unwritable folder fails here, before the simulation
    remove_leftovers(out_dir)
    # the whole run, post-processing included, completes or stops between samples: no half-written set
    with interrupts.deferred() as stop:
        try:
            res = (simulator or simulate)(resolved, fmu_dir, stop)
        except BaseException:
            if created and not any(out_dir.iterdir()):
                out_dir.rmdir()  # bad input leaves no trace
            raise
        res.info["spec_hash"] = spec_hash(scenario, fmu_dir)
        results.write(res, out_dir, table_format)  # the data first
        failures = measure(res, resolved)
        if figures is not None:
            failures.update(figures.run(res, resolved, out_dir))
        res.info["postprocess_failures"] = sorted(failures)
        results.write_meta(res, out_dir)
    if failures:
        raise _failed(res.name, out_dir, failures)
    return res, res.info["metrics"]
