"""Sweeps: plan the runs of a scenario's ``[sweep]``, execute them, summarize.

:func:`plan` is pure: it checks every run and lists what is left to do.
The pending runs go through the execution layer
(:func:`orchestrator.execution.execute.execute`): to any
:class:`concurrent.futures.Executor` (threads, spawned processes, a Dask
client's ``get_executor()``); each worker gets plain values (and the bytes of
any foreign FMU), writes nothing, and returns the run's data
(:mod:`orchestrator.execution.worker`); the client writes each run's table
(CSV or Parquet) and JSON as its result arrives. :func:`summarize` writes
``summary.csv`` and the sweep figure. :func:`sweep` chains the three on a
backend of :mod:`orchestrator.execution.executors` (local processes by
default, or a Dask cluster) with a progress bar.
"""
import contextlib
import dataclasses
import json
from pathlib import Path

import pandas as pd

from ..cosim import interrupts
from ..cosim.resolve import resolve
from ..cosim.results import check_format, strict_json
from ..cosim.scenario import expand, validate
from ..execution import agreement, engines
from ..execution.execute import backend_for, prepare, run_all
from ..execution.runspecs import Planner
from ..storage import atomic_write
from .folders import ENGINE, claim_folder, figure_file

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
        spec = planner.spec(resolved.scenario, values)
        specs.append(spec)
        done = planner.finished(resolved, spec)
        if done:
            finished[spec.name] = done
    return Plan(str(planner.out_dir), tuple(specs), finished)


def summarize(scenario, plan_result, results, figures=None):
    """The summary table of a sweep: written to ``summary.csv`` (atomically) with the sweep figure.

    Parameters
    ----------
    scenario : Scenario
        The swept scenario (its swept keys and name label the table and the figure).
    plan_result : Plan
        The sweep's plan; its finished runs are part of the summary.
    results : iterable of tuple
        ``(name, status, metrics)`` of the runs executed since, as
        :func:`orchestrator.execution.execute.execute` returns them.
    figures : Figures, optional
        Draws ``<name>_metrics.png`` (:meth:`orchestrator.presentation.figures.Figures.sweep`); None draws none.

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
    atomic_write(out_dir / "summary.csv", lambda h: summary.to_csv(h, index=False))
    if figures is not None:
        figures.sweep(scenario, summary, out_dir / figure_file(scenario.name, "metrics"))
    return summary


def sweep(scenario, out_dir, fmu_dir="build/fmus", jobs=None, log=print, executor=None, replace=False,
          cluster=None, scheduler=None, table_format="csv", figures=None, engine="auto",
          crosscheck=agreement.DEFAULT_RUNS):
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
    figures : Figures, optional
        Draws the sweep's figure (:func:`summarize`); None draws none.
    engine : {"auto", "batch", "fmu"}
        What runs the points (:func:`orchestrator.execution.engines.choose`): ``"auto"`` takes the
        batch engine where every point allows it. ``engine.json`` says which ran, and why.
    crosscheck : int
        On the batch engine, this many points run on both engines too (:mod:`orchestrator.execution.agreement`).

    Returns
    -------
    pandas.DataFrame
        As :func:`summarize`.

    Raises
    ------
    FlexcosimError
        A scenario, FMU, output-folder or cluster problem, before any run starts; or a run's error.
    EnginesDisagree
        The points run on both engines disagree; the summary is written.
    """
    check_format(table_format)
    agreement.check_count(crosscheck)
    planned = plan(scenario, out_dir, fmu_dir, table_format)  # pure: a bad value fails here, before anything is written
    points = [resolve(validate(s.raw, s.source)) for s in planned.specs]
    choice = engines.choose(points, engine)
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
        log(f"{scenario.name}: on the {choice.name} engine ({choice.why})")
        log(f"{scenario.name}: {len(planned.specs)} runs, {len(planned.finished)} already finished, "
            f"{len(pending)} to run")
        done = run_all(pending, backend, scenario.name, stop, engine=engines.sized(choice.engine, len(pending), jobs))
        record = dict(name=choice.name, why=choice.why)
        if choice.name == "batch":
            record["crosscheck"] = agreement.compare([planned.specs[k] for k in agreement.chosen(points, crosscheck)],
                                                     backend, stop)
    summary = summarize(scenario, planned, done, figures)
    atomic_write(Path(planned.out_dir) / ENGINE, lambda h: json.dump(strict_json(record), h, indent=2))
    agreement.require(record.get("crosscheck", {"runs": []}), scenario.name)
    return summary
