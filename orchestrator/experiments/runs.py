"""One scenario run end to end, and sweeps of runs: CSV, metrics, plots, resume, parallel workers."""
import concurrent.futures
import hashlib
import json
import multiprocessing
from pathlib import Path

import pandas as pd

from . import metrics, plots
from ..cosim import master, results
from ..fmu.build import built_digest, source_digest
from ..cosim.resolve import resolve
from ..cosim.scenario import expand, validate
from ..cosim.system import declared_set_point, fmu_files, open_system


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


def _worker(raw, source, out_dir, fmu_dir):
    scenario = validate(raw, source)
    res, m = run(resolve(scenario), out_dir, fmu_dir, figures=False)
    return scenario.name, res.status, m


def _finished(scenario, out_dir, fmu_dir):
    """``(status, metrics)`` of a finished run of this exact scenario and FMUs, metrics recomputed."""
    meta = Path(out_dir) / f"{scenario.name}.json"
    try:
        if json.loads(meta.read_text()).get("spec_hash") != spec_hash(scenario, fmu_dir):
            return None
        res = results.read(meta.with_suffix(".csv"))
    except (OSError, ValueError, KeyError):
        return None
    return res.status, metrics.compute(res, res.info["q_ref"], resolve(scenario).controller.model)


def sweep(scenario, out_dir, fmu_dir="build/fmus", jobs=1, log=print):
    """Run every point of a scenario's sweep (in parallel), skipping finished ones; write summary.csv."""
    from tqdm import tqdm

    points = expand(scenario)
    for _, point in points:  # every run's parameters are checked before anything runs
        resolve(point)
    out_dir = results.ensure_folder(out_dir)
    distinct = {(p.plant.fmu, p.controller.fmu, p.fmi_version): p for _, p in points}
    for point in distinct.values():
        fmu_files(point, fmu_dir)  # build once per set of FMUs, before the workers start
    done, pending = {}, []
    for values, point in points:
        finished = _finished(point, out_dir, fmu_dir)
        if finished:
            done[point.name] = finished
        else:
            pending.append(point)
    log(f"{scenario.name}: {len(points)} runs, {len(done)} already finished, {len(pending)} to run")
    if pending:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=context) as pool:
            futures = [pool.submit(_worker, p.raw, p.source, str(out_dir), str(fmu_dir)) for p in pending]
            for future in tqdm(concurrent.futures.as_completed(futures), total=len(futures), desc=scenario.name,
                               unit="run"):
                name, status, m = future.result()
                done[name] = (status, m)
    rows = []
    for values, point in points:
        status, m = done[point.name]
        rows.append(dict(run=point.name, **values, status=status, **m))
    summary = pd.DataFrame(rows)
    results._atomic_write(out_dir / "summary.csv", lambda h: summary.to_csv(h, index=False))
    _sweep_figures(scenario, summary, out_dir)
    return summary


def _sweep_figures(scenario, summary, out_dir):
    keys = [k for k, _ in scenario.sweep]
    numeric = [k for k in keys if pd.api.types.is_numeric_dtype(summary[k])]
    if not numeric:
        return
    x, others = numeric[0], [k for k in keys if k != numeric[0]]
    shown = [m for m in ("final_error_l1", "final_error_l2", "iae_l1", "tv_i_m1", "h_zeta_max_increase",
                         "activity_ratio") if m in summary]
    plots.sweep_metrics(summary, x, shown, out_dir / f"{scenario.name}_metrics.png", group=others or None)
