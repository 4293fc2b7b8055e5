"""One scenario run end to end (CSV, metrics, plots) and the key that identifies it (sweeps: sweeps.py)."""
import hashlib
import json

from . import metrics, plots
from ..cosim import master, results
from ..fmu.build import built_digest, source_digest
from ..cosim.system import declared_set_point, open_system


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
        The plant's and the controller's digest ("" for a foreign FMU that carries none).

    Raises
    ------
    BuildError
        The FMU sources are incomplete or the FMI runtime is not installed.
    """
    return tuple(_digest(scenario, role, fmu_dir) for role in ("plant", "controller"))


def _digest(scenario, role, fmu_dir):
    fmu = getattr(scenario, role).fmu
    if fmu.endswith(".fmu"):  # foreign: flexcosim does not build it
        return built_digest(scenario.fmu_path(role, fmu_dir)) or ""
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
    text = json.dumps([scenario.raw, list(digests)], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run(resolved, out_dir, fmu_dir="build/fmus", figures=True):
    """Run one scenario end to end: the co-simulation, its metrics, its files.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved (:func:`orchestrator.cosim.resolve.resolve`).
    out_dir : path-like
        Folder for ``<name>.csv``, ``<name>.json`` and the figures (created if missing).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.
    figures : bool
        Write ``<name>_positions.png`` and ``<name>_control.png``.

    Returns
    -------
    results : Results
    metrics : dict

    Raises
    ------
    FlexcosimError
        A scenario, FMU or output-folder problem.
    """
    scenario = resolved.scenario
    with open_system(resolved, fmu_dir) as system:
        res = master.run(system, scenario)
        q_ref = resolved.set_point or declared_set_point(system.controller)
    res.info["q_ref"] = q_ref
    res.info["metrics"] = metrics.compute(res, q_ref, resolved.controller.model)
    res.info["spec_hash"] = spec_hash(scenario, fmu_dir)
    out_dir = results.ensure_folder(out_dir)
    if figures:
        plots.positions(res, out_dir / f"{res.name}_positions.png", q_ref)
        plots.control(res, out_dir / f"{res.name}_control.png", resolved.saturation_bounds)
    results.write(res, out_dir)
    return res, res.info["metrics"]
