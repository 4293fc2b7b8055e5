"""Monte Carlo studies: a scenario's ``[montecarlo]`` distributions sampled, each sample one run of a sweep.

Sample ``i`` (:mod:`orchestrator.studies.sampling`) sets the sampled keys
of the scenario, and is named ``<name>-<iiiii>`` (five digits or more, the
same whatever N). It is then resolved like any scenario: one that breaks a
model's condition (a1*a2 <= b^2, a damping <= 0, ...) is **rejected**, not
run, with the resolution's message as its reason. The others run as
:class:`~orchestrator.execution.runspecs.RunSpec` s through the sweep
machinery (any backend of :mod:`orchestrator.execution.executors`); each
ends **completed**, **diverged** or **failed** (an FMU or metric error: said,
and run again by the next rerun).

Files in the output folder:

- ``<run>.json`` per simulated sample: its status, metrics and key (with
  ``tables``, also ``<run>.csv``, or ``<run>.parquet`` with ``table_format="parquet"``).
  A rerun redoes exactly the samples whose files do not carry their key
  (:class:`~orchestrator.execution.runspecs.Planner`), and rejected samples
  are found again by resolution.
- ``montecarlo.csv``: a row per sample: ``sample``, ``run``, the sampled
  values, ``outcome``, ``status``, the metrics (empty for a rejected sample).
- ``montecarlo.json``: the settings, the counts per outcome, the probability
  of converging (converging runs over completed and diverged ones), and per
  metric the 5, 50 and 95 % quantiles, mean, min and max over the completed
  runs' finite values, with how many values were not finite (left out). No
  statistic includes a NaN; one of no values is null.
- ``<name>_histograms.png`` (the main metrics) and ``<name>_scatter.png``
  (each main metric against each sampled key); ``sweep.json`` (the folder's
  identity: the scenario and the seed; N may change between reruns).

Memory: no run's table stays on the client (it is written, or not kept at
all: by default only the metrics come back); the client holds one row of
numbers per sample, as ``montecarlo.csv`` does.
"""
import contextlib
import dataclasses
import json
from pathlib import Path

import pandas as pd

from ..cosim import interrupts
from ..cosim.resolve import resolve
from ..cosim.results import check_format, strict_json
from ..cosim.overrides import apply, apply_all
from ..cosim.scenario import validate
from ..errors import FlexcosimError, PostprocessError, ScenarioError
from ..execution import agreement, engines
from ..execution.execute import backend_for, prepare, run_all
from ..execution.runspecs import Planner
from ..storage import atomic_write
from . import sampling
from .folders import claim_folder
from .statistics import OUTCOMES, statistics

TABLE, STATISTICS = "montecarlo.csv", "montecarlo.json"
_CHUNK = 1024  # samples drawn at once


@dataclasses.dataclass(frozen=True)
class Sample:
    """One sample of a study: its values, and what is known of it before anything runs.

    Attributes
    ----------
    index : int
    name : str
        The run's name, ``<name>-<iiiii>``.
    values : dict
        Sampled key -> value.
    rejected : str
        The reason it is not run ("" if it runs).
    key : str
        The run's key ("" if rejected).
    finished : tuple or None
        ``(status, metrics)`` read back from its files, if finished.
    """

    index: int
    name: str
    values: dict
    rejected: str = ""
    key: str = ""
    finished: tuple | None = None


@dataclasses.dataclass(frozen=True)
class MonteCarloPlan:
    """Every sample of a study, in order, with what is left to run.

    Attributes
    ----------
    scenario : Scenario
        The scenario with its ``[montecarlo]`` table.
    samples : tuple of Sample
    seed : int
    identity : dict
        What the folder's ``sweep.json`` records: the raw scenario with the seed, without N.
    planner : Planner
        Makes the runs' specs (its ``out_dir`` and ``fmu_dir`` are absolute).
    """

    scenario: object
    samples: tuple
    seed: int
    identity: dict
    planner: Planner

    @property
    def pending(self):
        """The samples still to run, in order."""
        return tuple(s for s in self.samples if not s.rejected and s.finished is None)

    def spec(self, sample):
        """The run spec of a sample (made when it is submitted, so that specs are not all held).

        Parameters
        ----------
        sample : Sample
            A sample that is not rejected.

        Returns
        -------
        RunSpec
        """
        return self.planner.spec(_validated(self.scenario, sample.index, sample.values), sample.values)


def _base(scenario):
    return {k: v for k, v in scenario.raw.items() if k != "montecarlo"}


def _validated(scenario, index, values):
    """Sample ``index``'s scenario, validated (ScenarioError: it is rejected)."""
    source = f"{scenario.source} [montecarlo sample {index}]"
    items = list(values.items()) + [("name", f"{scenario.name}-{index:05d}")]
    return validate(apply_all(_base(scenario), items, source), source)


def _resolved(scenario, index, values):
    """Sample ``index``'s scenario, validated and resolved (ScenarioError: it is rejected)."""
    return resolve(_validated(scenario, index, values))


def check(scenario, samples=None, seed=None):
    """Check a study before anything is drawn: its settings, and each key at its distribution's median.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario.
    samples, seed : int, optional
        ``--samples`` and ``--seed``; default those of the ``[montecarlo]`` table.

    Returns
    -------
    samples, seed : int

    Raises
    ------
    ScenarioError
        No ``[montecarlo]`` table, N or seed missing or not whole numbers in range, or a key whose
        median makes the scenario invalid (an unknown parameter, a string, an integer setting).
    """
    where, table = f"{scenario.source}: montecarlo", scenario.montecarlo
    if table is None:
        raise ScenarioError([f"{scenario.source}: has no [montecarlo] table to sample (see the scenario schema)"])
    samples = table.samples if samples is None else samples
    seed = table.seed if seed is None else seed
    problems = []
    for name, value, least in (("samples", samples, 1), ("seed", seed, 0)):
        if value is None:
            problems.append(f"{where}: {name}: give --{name} or {name} = ... in [montecarlo]")
        elif isinstance(value, bool) or not isinstance(value, int) or value < least:
            problems.append(f"{where}: {name}: must be a whole number >= {least}, got {value!r}")
    for key, distribution in table.distributions:
        median = sampling.median(distribution)
        try:
            resolve(validate(apply(_base(scenario), key, median, scenario.source), scenario.source))
        except ScenarioError as error:
            problems += [f"{where}.{key}: with {key} = {median:.6g} (its distribution's median) the scenario is "
                         f"invalid: {p.removeprefix(f'{scenario.source}: ')}" for p in error.problems]
    if problems:
        raise ScenarioError(problems)
    return samples, seed


def plan(scenario, out_dir, fmu_dir="build/fmus", samples=None, seed=None, tables=False, table_format="csv"):
    """Draw every sample, reject those outside the models' conditions, find those finished; write nothing.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[montecarlo]`` table.
    out_dir : path-like
        The study's folder (it need not exist).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built.
    samples, seed : int, optional
        N and the seed; default those of the table.
    tables : bool
        The runs keep their tables (a run is finished only with its table).
    table_format : {"csv", "parquet"}
        The format of the tables.

    Returns
    -------
    MonteCarloPlan

    Raises
    ------
    ScenarioError
        As :func:`check`.
    """
    samples, seed = check(scenario, samples, seed)
    planner, drawn = Planner(out_dir, fmu_dir, tables, table_format), []
    for start in range(0, samples, _CHUNK):
        for index, values in enumerate(sampling.draw(scenario.montecarlo, seed, start, min(samples, start + _CHUNK)),
                                       start):
            name = f"{scenario.name}-{index:05d}"
            try:
                resolved = _resolved(scenario, index, values)
            except ScenarioError as error:
                source = f"{scenario.source} [montecarlo sample {index}]: "
                drawn.append(Sample(index, name, values, "; ".join(p.removeprefix(source) for p in error.problems)))
                continue
            spec = planner.spec(resolved.scenario, values)
            drawn.append(Sample(index, name, values, key=spec.key, finished=planner.finished(resolved, spec)))
    identity = apply(scenario.raw, "montecarlo.seed", seed)
    identity["montecarlo"].pop("samples", None)
    return MonteCarloPlan(scenario, tuple(drawn), seed, identity, planner)


@dataclasses.dataclass(frozen=True)
class Study:
    """What a Monte Carlo study gives back.

    Attributes
    ----------
    table : pandas.DataFrame
        As ``montecarlo.csv``.
    statistics : dict
        As ``montecarlo.json``.
    """

    table: object
    statistics: dict

    def describe(self):
        """One line: the counts per outcome and the probability of converging."""
        counts, p = self.statistics["counts"], self.statistics["converging"]["probability"]
        return (f"{len(self.table)} samples: " + ", ".join(f"{counts[o]} {o}" for o in OUTCOMES)
                + f"; P(converging) = {'n/a' if p is None else f'{p:.3g}'}")


def montecarlo(scenario, out_dir, fmu_dir="build/fmus", samples=None, seed=None, jobs=None, cluster=None,
               scheduler=None, executor=None, replace=False, tables=False, log=print, table_format="csv",
               figures=None, engine="auto", crosscheck=agreement.DEFAULT_RUNS):
    """Run a Monte Carlo study: sample, run what is not finished, write the table, statistics and figures.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[montecarlo]`` table.
    out_dir : path-like
        The study's folder.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built here if missing or stale).
    samples, seed : int, optional
        N and the seed; default those of the table.
    jobs, cluster, scheduler, executor
        Where the runs execute (:func:`orchestrator.execution.executors.open_backend`).
    replace : bool
        Replace another study's or sweep's files in ``out_dir`` instead of refusing.
    tables : bool
        Keep each run's table (``<run>.csv`` or ``<run>.parquet``, see ``table_format``); by default only its JSON.
    log : callable
        Told how many samples there are, finished, rejected and to run.
    table_format : {"csv", "parquet"}
        The format of the tables kept (``"parquet"`` needs ``tables``); ``montecarlo.csv`` is CSV whatever it is.
    figures : Figures, optional
        Draws the study's figures (:func:`summarize`); None draws none.
    engine : {"auto", "batch", "fmu"}
        What runs the samples (:func:`orchestrator.execution.engines.choose`): ``"auto"`` takes the
        batch engine wherever the scenario allows it.
    crosscheck : int
        On the batch engine, this many samples run on both engines too
        (:mod:`orchestrator.execution.agreement`); 0 checks none.

    Returns
    -------
    Study

    Raises
    ------
    FlexcosimError
        Bad input (exit 2), before anything is written: also a format other than CSV without ``tables``,
        and ``--engine batch`` for a scenario that the batch engine does not run.
    PostprocessError
        A figure failed; the table and the statistics are written.
    EnginesDisagree
        The samples run on both engines disagree; the table and the statistics are written.
    Interrupted
        A stop signal; the finished runs are kept, nothing else is written.
    """
    check_format(table_format)
    agreement.check_count(crosscheck)
    if table_format != "csv" and not tables:  # it would write nothing in that format
        raise FlexcosimError(f"table format {table_format!r}: a study keeps the samples' tables only with --tables "
                             f"(tables=True)")
    planned = plan(scenario, out_dir, fmu_dir, samples, seed, tables, table_format)
    where = (jobs, cluster, scheduler, executor)
    with interrupts.deferred() as stop, contextlib.ExitStack() as stack:
        first = next((s for s in planned.samples if not s.rejected), None)
        specs = [planned.spec(first)] if first else []
        choice = engines.choose([_resolved(scenario, first.index, first.values)] if first else [], engine)
        backend = stack.enter_context(backend_for(planned.pending, specs, *where))
        stop.raise_if_set()
        kept = table_format if tables else None  # a study without tables fits a folder of either format
        if claim_folder(scenario, out_dir, replace, log, raw=planned.identity, table_format=kept):
            planned = plan(scenario, out_dir, fmu_dir, samples, seed, tables, table_format)  # the others are gone
            if planned.pending and backend.executor is None:
                backend = stack.enter_context(backend_for(planned.pending, specs, *where))
        prepare(out_dir, [_resolved(scenario, first.index, first.values).scenario] if first else [], fmu_dir)
        pending, table = planned.pending, scenario.montecarlo
        rejected = sum(bool(s.rejected) for s in planned.samples)
        if pending and (cluster or scheduler):
            log(f"{scenario.name}: running on {backend.label}")
        log(f"{scenario.name}: on the {choice.name} engine ({choice.why})")
        log(f"{scenario.name}: {len(planned.samples)} samples ({table.sampling}, seed {planned.seed}, "
            f"{len(table.keys)} keys), {len(planned.samples) - len(pending) - rejected} already finished, "
            f"{rejected} rejected, {len(pending)} to run")
        done = run_all((planned.spec(s) for s in pending), backend, scenario.name, stop, len(pending), tolerate=True,
                       engine=engines.sized(choice.engine, len(pending), jobs, tables))
        record = _engine_record(planned, choice, crosscheck, backend, stop)
    study = summarize(planned, done, figures, record)
    agreement.require(record.get("crosscheck", {"runs": []}), scenario.name)
    return study


def _engine_record(planned, choice, count, backend, stop):
    """What ``montecarlo.json`` says of the engine: which, why, and (batch) the samples run on both engines."""
    record = dict(name=choice.name, why=choice.why)
    if choice.name == "batch":
        ran = [s for s in planned.samples if not s.rejected]
        picked = [ran[k] for k in agreement.chosen(ran, count)]
        record["crosscheck"] = agreement.compare([planned.spec(s) for s in picked], backend, stop)
    return record


def _outcome(status):
    if status == "completed":
        return "completed"
    return next((o for o in ("diverged", "failed", "rejected") if status.startswith(o)), "failed")


def summarize(planned, results, figures=None, engine=None):
    """Write ``montecarlo.csv``, ``montecarlo.json`` and the figures of a study (atomically).

    Parameters
    ----------
    planned : MonteCarloPlan
    results : iterable of tuple
        ``(name, status, metrics)`` of the runs since the plan.
    figures : Figures, optional
        Draws the histograms and scatter plots
        (:meth:`orchestrator.presentation.figures.Figures.montecarlo`); None draws none.
    engine : dict, optional
        The engine's record (which, why, the cross-check), into ``montecarlo.json`` as ``engine``.

    Returns
    -------
    Study

    Raises
    ------
    ValueError
        A sample to run has no result.
    PostprocessError
        A figure failed (the table and the statistics are written first).
    """
    done = {name: (status, m) for name, status, m in results}
    missing = [s.name for s in planned.pending if s.name not in done]
    if missing:
        raise ValueError(f"{planned.scenario.name}: no result for {', '.join(missing)}")
    rows = []
    for s in planned.samples:
        status, m = (f"rejected: {s.rejected}", {}) if s.rejected else (s.finished or done[s.name])
        rows.append(dict(sample=s.index, run=s.name, **s.values, outcome=_outcome(status), status=status, **m))
    table = pd.DataFrame(rows)
    out_dir = Path(planned.planner.out_dir)
    atomic_write(out_dir / TABLE, lambda h: table.to_csv(h, index=False))
    stats = statistics(table, planned.scenario.montecarlo, planned.seed)
    if engine is not None:
        stats["engine"] = engine
    failed = figures.montecarlo(planned.scenario, table, out_dir) if figures is not None else {}
    if failed:
        stats["figures_failed"] = failed
    atomic_write(out_dir / STATISTICS, lambda h: json.dump(strict_json(stats), h, indent=2, allow_nan=False))
    if failed:
        raise PostprocessError("\n  ".join([f"{planned.scenario.name}: the table and statistics are written to "
                                            f"{out_dir}, but these figures failed:"]
                                           + [f"{k}: {v}" for k, v in failed.items()]))
    return Study(table, stats)
