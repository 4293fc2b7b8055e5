"""Sweeps through an executor seam: plan the runs, execute them on any Executor, summarize.

:func:`plan` is pure: it checks every run and lists what is left to do.
:func:`execute` sends the pending runs to any :class:`concurrent.futures.Executor`
(threads, spawned processes, a Dask client's ``get_executor()``); each worker
gets plain values (and the bytes of any foreign FMU), writes nothing, and
returns the run's data (:mod:`orchestrator.experiments.worker`); the client
writes each run's table (CSV or Parquet) and JSON as its result arrives. :func:`summarize`
writes ``summary.csv`` and the sweep figure. :func:`sweep` chains the three
on a backend of :mod:`orchestrator.experiments.executors` (local processes
by default, or a Dask cluster) with a progress bar.
"""
import contextlib
import dataclasses
import hashlib
import json
from pathlib import Path

import pandas as pd

from fmus.parameters import describe

from . import metrics, plots
from .. import registry
from .runspecs import Planner, RunSpec, backend_for, execute, prepare, run_all  # noqa: F401 - RunSpec, execute: API
from ..cosim import interrupts
from ..cosim.resolve import resolve
from ..cosim.results import _atomic_write, check_format, ensure_folder, run_of
from ..errors import FlexcosimError
from ..cosim.scenario import expand, validate
from ..interop.ssp_import import portable

@dataclasses.dataclass(frozen=True)
class Plan:
    """The runs of a sweep in product order, and those already finished.

    Attributes
    ----------
    out_dir : str
        Absolute path of the output folder.
    specs : tuple of RunSpec
        Every run, in the order of :func:`orchestrator.cosim.scenario.expand`.
    finished : dict
        Run name -> ``(status, metrics)`` of each run whose files match its key.
    """

    out_dir: str
    specs: tuple
    finished: dict

    @property
    def pending(self):
        """The specs still to run, in product order."""
        return tuple(s for s in self.specs if s.name not in self.finished)


def plan(scenario, out_dir, fmu_dir="build/fmus", table_format="csv"):
    """Expand and check a sweep, and find the runs already finished; write nothing.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[sweep]`` (without one: a single run).
    out_dir : path-like
        The sweep's output folder (it need not exist).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (they need not be built yet).
    table_format : {"csv", "parquet"}
        The format of the runs' tables.

    Returns
    -------
    Plan
        A run is finished when its ``<name>.json`` carries the run's key and
        describes its table (``<name>.csv`` or ``<name>.parquet``); its metrics
        are then recomputed from that table.

    Raises
    ------
    ScenarioError
        A run's parameters are invalid; the message names the run, ``[sweep run i]``, and the key.
    BuildError
        The FMU sources are incomplete or the FMI runtime is missing.
    """
    points = [(values, resolve(point)) for values, point in expand(scenario)]  # every run checked first
    planner = Planner(out_dir, fmu_dir, table_format=table_format)
    specs, finished = [], {}
    for values, resolved in points:
        spec = planner.spec(resolved, values)
        specs.append(spec)
        done = planner.finished(resolved, spec)
        if done:
            finished[spec.name] = done
    return Plan(str(planner.out_dir), tuple(specs), finished)


def summarize(scenario, plan_result, results):
    """The summary table of a sweep: written to ``summary.csv`` (atomically) with the sweep figure.

    Parameters
    ----------
    scenario : Scenario
        The swept scenario (its swept keys and name label the table and the figure).
    plan_result : Plan
        The sweep's plan; its finished runs are part of the summary.
    results : iterable of tuple
        ``(name, status, metrics)`` of the runs executed since, as :func:`execute` returns them.

    Returns
    -------
    pandas.DataFrame
        One row per run in product order: ``run``, the swept keys, ``status``, the metrics.

    Raises
    ------
    ValueError
        A run of the plan has no result.
    """
    done = dict(plan_result.finished)
    done.update((name, (status, m)) for name, status, m in results)
    missing = [s.name for s in plan_result.specs if s.name not in done]
    if missing:
        raise ValueError(f"{scenario.name}: no result for {', '.join(missing)}")
    summary = pd.DataFrame([dict(run=s.name, **s.values, status=done[s.name][0], **done[s.name][1])
                            for s in plan_result.specs])
    out_dir = Path(plan_result.out_dir)
    _atomic_write(out_dir / "summary.csv", lambda h: summary.to_csv(h, index=False))
    _sweep_figures(scenario, summary, out_dir)
    return summary


MANIFEST = "sweep.json"


def _differences(old, new, prefix=""):
    """The dotted keys whose values differ between two raw scenarios."""
    keys = []
    for key in sorted(set(old) | set(new), key=str):
        dotted = f"{prefix}{key}"
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += _differences(a, b, f"{dotted}.")
        elif a != b:
            keys.append(dotted)
    return keys


def _is_run(meta):
    """True if ``meta`` is the JSON of a flexcosim run."""
    try:
        data = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "spec_hash" in data


#: Files of a whole sweep or Monte Carlo study (besides its runs'), removed with its runs by ``replace``.
FOLDER_FILES = ("summary.csv", "montecarlo.csv", "montecarlo.json")
FOLDER_FIGURES = ("metrics", "histograms", "scatter")  # <name>_<figure>.png


def claim_folder(scenario, out_dir, replace=False, log=print, raw=None, table_format="csv"):
    """Make ``out_dir`` the folder of this sweep: check what it was made from, and record it.

    ``sweep.json`` records the raw scenario (``--set`` values included) that
    a sweep folder holds the runs of, and the format of their tables. A rerun
    with other settings would mix two sweeps beside one ``summary.csv``, so it
    is refused, unless ``replace`` removes the other sweep's files first.

    Parameters
    ----------
    scenario : Scenario
        The swept scenario.
    out_dir : path-like
        The sweep's folder (created if missing).
    replace : bool
        Remove the files of another sweep found there (its runs, summary and figure) instead of refusing.
    log : callable
        Told when files are replaced.
    raw : dict, optional
        What identifies the folder's runs, if not ``scenario.raw`` (a Monte Carlo study: its seed).
    table_format : {"csv", "parquet"} or None
        The format of the runs' tables, recorded as ``format``; another one is refused as other
        settings are. None: the runs keep no tables (a Monte Carlo study without them), so any format goes.

    Returns
    -------
    bool
        True if another sweep's files were removed.

    Raises
    ------
    FlexcosimError
        The folder holds another sweep, and ``replace`` is False; the message says how to go on.
    """
    out_dir = ensure_folder(out_dir)
    manifest = Path(out_dir) / MANIFEST
    raw = portable(scenario.raw) if raw is None else raw
    identity = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
    old = _read_manifest(manifest)
    before = None if old is None else old.get("format", "csv")  # a folder made before the choice holds CSV
    other_format = table_format is not None and before not in (None, table_format)
    replaced = old is not None and (old.get("identity") != identity or other_format)
    if replaced:
        if not replace:
            other = f"sweep {old['name']!r}" if old["name"] else "another sweep"
            why = _why(old, raw, identity, table_format if other_format else None)
            raise FlexcosimError(f"{out_dir} holds the runs of {other} made with other settings ({why}); run into "
                                 f"a new folder with --out NEW_DIR, or replace this one with --replace")
        name = old.get("name", "")
        log(f"{scenario.name}: replaced {_remove_sweep(out_dir, name)} files of sweep {name!r} in {out_dir}")
    recorded = before if table_format is None and not replaced else table_format  # no tables: the folder's stay
    if old is None or replaced or recorded != before:
        record = dict(name=scenario.name, identity=identity, format=recorded, source=scenario.source, raw=raw)
        _atomic_write(manifest, lambda h: json.dump(record, h, indent=2, default=str))
    return replaced


def _read_manifest(manifest):
    """A folder's ``sweep.json``: None if there is none; one that matches no sweep if it is unreadable."""
    try:
        old = json.loads(manifest.read_text())
        if not (isinstance(old, dict) and isinstance(old.get("name"), str)):
            raise ValueError("not a sweep.json")
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"name": "", "identity": "unreadable"}
    return old


def _why(old, raw, identity, table_format):
    """How a folder's sweep differs from this one: its dotted keys, and ``table_format`` if that is new."""
    if not isinstance(old.get("raw"), dict):
        return "its sweep.json cannot be read"
    differ = _differences(old["raw"], raw) if old.get("identity") != identity else []
    if table_format:
        differ.append(f"format ({old.get('format', 'csv')}, now {table_format})")
    return f"they differ in {', '.join(differ)}"


def _remove_sweep(out_dir, name):
    """Remove the files of sweep ``name`` from ``out_dir`` (its runs', summary's and figures'); how many."""
    # its runs are <name>-<i> (a scenario without [sweep] runs as <name>), their files <run>.csv or .parquet,
    # .json, .units.json; without a readable name, the runs are those whose JSON flexcosim wrote (a spec_hash)
    folder_files = FOLDER_FILES + tuple(f"{name}_{figure}.png" for figure in FOLDER_FIGURES)
    stale = [p for p in Path(out_dir).iterdir() if p.name in folder_files
             or (p.suffix in (".csv", ".parquet", ".json", ".png")
                 and ((name and (run_of(p) == name or run_of(p).startswith(f"{name}-")))
                      or (not name and _is_run(p.with_name(f"{run_of(p)}.json")))))]
    for path in stale:
        path.unlink()
    return len(stale)


def sweep(scenario, out_dir, fmu_dir="build/fmus", jobs=None, log=print, executor=None, replace=False,
          cluster=None, scheduler=None, table_format="csv"):
    """Run every point of a scenario's sweep, skipping finished ones; write ``summary.csv``.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[sweep]``.
    out_dir : path-like
        Folder for every run's table and JSON, ``summary.csv`` and ``<name>_metrics.png``.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built here if missing or stale).
    jobs : int, optional
        Worker processes: local ones (default 2), or those of ``cluster="local"`` (default: one per core).
    log : callable
        Called with one line: how many runs, how many finished, how many to run, and where.
    executor : concurrent.futures.Executor, optional
        Run on this executor (not shut down) instead of a spawned process pool of ``jobs`` workers.
    replace : bool
        Replace the runs of another sweep found in ``out_dir`` (see :func:`claim_folder`).
    cluster : str, optional
        ``"local"``: run on a Dask ``LocalCluster`` started for this sweep.
    scheduler : str, optional
        Run on the Dask cluster of the scheduler at this address.
    table_format : {"csv", "parquet"}
        The format of each run's table (``summary.csv`` is CSV whatever it is).

    Returns
    -------
    pandas.DataFrame
        As :func:`summarize`.

    Raises
    ------
    FlexcosimError
        A scenario, FMU, output-folder or cluster problem, before any run starts; or a run's error.
    """
    check_format(table_format)
    planned = plan(scenario, out_dir, fmu_dir, table_format)  # pure: a bad value fails here, before anything is written
    where = (jobs, cluster, scheduler, executor)
    with interrupts.deferred() as stop, contextlib.ExitStack() as stack:
        backend = stack.enter_context(backend_for(planned.pending, planned.specs, *where))
        stop.raise_if_set()
        if claim_folder(scenario, out_dir, replace, log, table_format=table_format):
            planned = plan(scenario, out_dir, fmu_dir, table_format)  # the other sweep's runs are gone
            if planned.pending and backend.executor is None:
                backend = stack.enter_context(backend_for(planned.pending, planned.specs, *where))
        prepare(out_dir, [validate(s.raw, s.source) for s in planned.specs], fmu_dir)
        pending = planned.pending
        if pending and (cluster or scheduler):
            log(f"{scenario.name}: running on {backend.label}")
        log(f"{scenario.name}: {len(planned.specs)} runs, {len(planned.finished)} already finished, "
            f"{len(pending)} to run")
        done = run_all(pending, backend, scenario.name, stop)
    return summarize(scenario, planned, done)


def _sweep_figures(scenario, summary, out_dir):
    keys = [k for k, _ in scenario.sweep]
    numeric = [k for k in keys if pd.api.types.is_numeric_dtype(summary[k])]
    if not numeric:
        return
    x, others = numeric[0], [k for k in keys if k != numeric[0]]
    shown = [m for m in ("final_error_l1", "final_error_l2", "iae_l1", "tv_i_m1", "chatter_i_m1", "chatter_i_m2",
                         "h_zeta_max_increase", "activity_ratio") if m in summary]
    units = {m: metrics.unit(m) for m in shown}
    units[x] = _key_unit(scenario, x)
    plots.sweep_metrics(summary, x, shown, out_dir / f"{scenario.name}_metrics.png", group=others or None,
                        units=units)


def _key_unit(scenario, key):
    """The unit of a swept dotted key: a time [s], a parameter of a registered model (its unit), else ''."""
    if key in ("stop_time", "start_time", "output_interval") or key.endswith(".step"):
        return "s"
    name, _, rest = key.partition(".parameters.")
    model = registry.model(scenario.component(name).fmu) if rest and name in scenario.names else None
    units = {n: u for cls in (model.parameter_classes if model else ()) for n, _, u, _ in describe(cls)}
    return units.get(rest, "")
