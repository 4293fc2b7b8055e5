"""Sweeps through an executor seam: plan the runs, execute them on any Executor, summarize.

:func:`plan` is pure: it checks every run and lists what is left to do.
:func:`execute` sends the pending runs to any :class:`concurrent.futures.Executor`
(threads, spawned processes, a Dask client's ``get_executor()``); each worker
gets plain values and writes only its own run's files. :func:`summarize`
writes ``summary.csv`` and the sweep figure, on the client. :func:`sweep`
chains the three with a local process pool and a progress bar.
"""
import concurrent.futures
import ctypes
import dataclasses
import hashlib
import json
import multiprocessing
import signal
import sys
from pathlib import Path

import pandas as pd

from . import metrics, plots
from .runs import fmu_digests, run, spec_hash
from ..cosim import interrupts
from ..cosim.resolve import resolve
from ..cosim.results import _atomic_write, ensure_folder, read, remove_leftovers
from ..errors import FlexcosimError
from ..cosim.scenario import expand, validate
from ..cosim.system import fmu_files


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep, in plain values that a worker anywhere can use.

    Attributes
    ----------
    name : str
        The run's name, ``<sweep name>-<index>``: the stem of its files.
    values : dict
        Swept key -> this run's value.
    raw : dict
        The run's raw scenario (the sweep applied).
    source : str
        Its source for messages, ``<file> [sweep run i]``.
    out_dir, fmu_dir : str
        Absolute paths of the output folder and of the FMU folder.
    key : str
        :func:`orchestrator.experiments.runs.spec_hash` of the run.
    """

    name: str
    values: dict
    raw: dict
    source: str
    out_dir: str
    fmu_dir: str
    key: str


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


def plan(scenario, out_dir, fmu_dir="build/fmus"):
    """Expand and check a sweep, and find the runs already finished; write nothing.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[sweep]`` (without one: a single run).
    out_dir : path-like
        The sweep's output folder (it need not exist).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (they need not be built yet).

    Returns
    -------
    Plan
        A run is finished when its ``<name>.json`` carries the run's key; its
        metrics are then recomputed from ``<name>.csv``.

    Raises
    ------
    ScenarioError
        A run's parameters are invalid; the message names the run, ``[sweep run i]``, and the key.
    BuildError
        The FMU sources are incomplete or the FMI runtime is missing.
    """
    out_dir, fmu_dir = Path(out_dir).absolute(), Path(fmu_dir).absolute()
    points = [(values, resolve(point)) for values, point in expand(scenario)]  # every run checked first
    specs, finished, digests = [], {}, {}
    for values, resolved in points:
        point = resolved.scenario
        fmus = tuple(point.fmu_path(name, fmu_dir) for name in point.names)
        if fmus not in digests:  # hashing the sources takes ~10 ms: once per set of FMUs
            digests[fmus] = fmu_digests(point, fmu_dir)
        spec = RunSpec(point.name, values, point.raw, point.source, str(out_dir), str(fmu_dir),
                       spec_hash(point, fmu_dir, digests[fmus]))
        specs.append(spec)
        done = _finished(resolved, out_dir, spec.key)
        if done:
            finished[spec.name] = done
    return Plan(str(out_dir), tuple(specs), finished)


def _finished(resolved, out_dir, key):
    """``(status, metrics)`` of the run's files if they carry ``key``, metrics recomputed; else None."""
    meta = Path(out_dir) / f"{resolved.scenario.name}.json"
    try:
        if json.loads(meta.read_text()).get("spec_hash") != key:
            return None
        res = read(meta.with_suffix(".csv"), verify=True)  # a CSV cut short or replaced is not finished
        return res.status, metrics.compute(res, res.info["q_ref"], resolved.controller_model)
    except (OSError, ValueError, KeyError, AttributeError, TypeError):  # anything else than our own files
        return None


def _worker(raw, source, out_dir, fmu_dir):
    """One run, no figures: ``(name, status, metrics)``. Plain arguments, so any executor can ship it."""
    scenario = validate(raw, source)
    res, m = run(resolve(scenario), out_dir, fmu_dir, figures=False)
    return scenario.name, res.status, m


def _worker_init():
    """Worker processes leave Ctrl-C to the sweep, and die with it even when it is killed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def execute(specs, executor, progress=None, stop=None, abort=None):
    """Run specs on an executor and collect their results as they complete.

    Each worker writes its own run's CSV and JSON into ``spec.out_dir``; it
    builds FMUs that are missing, so build them first (:func:`sweep` does).

    Parameters
    ----------
    specs : iterable of RunSpec
        Usually :attr:`Plan.pending`.
    executor : concurrent.futures.Executor
        Any executor: threads, processes (spawn context), a Dask client's ``get_executor()``.
        It is not shut down.
    progress : callable, optional
        Called with each result as it arrives.
    stop : StopRequest, optional
        Looked at every 0.1 s (:func:`orchestrator.cosim.interrupts.deferred`).
    abort : callable, optional
        Called first when the runs end early (an error or a stop signal), e.g. to kill the workers.

    Returns
    -------
    list of tuple
        ``(name, status, metrics)`` per run, in the order the runs finished.

    Raises
    ------
    Exception
        The first error a worker raised; the runs not yet started are cancelled.
    Interrupted
        A stop signal arrived; the runs not yet started are cancelled.
    """
    futures = [executor.submit(_worker, s.raw, s.source, s.out_dir, s.fmu_dir) for s in specs]
    done, waiting = [], set(futures)
    try:
        while waiting:
            finished, waiting = concurrent.futures.wait(waiting, timeout=0.1,
                                                        return_when=concurrent.futures.FIRST_COMPLETED)
            for future in finished:
                done.append(future.result())
                if progress:
                    progress(done[-1])
            if stop:
                stop.raise_if_set()
    except BaseException:
        if abort:
            abort()
        for future in futures:  # start no further runs
            future.cancel()
        raise
    return done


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


def claim_folder(scenario, out_dir, replace=False, log=print):
    """Make ``out_dir`` the folder of this sweep: check what it was made from, and record it.

    ``sweep.json`` records the raw scenario (``--set`` values included) that
    a sweep folder holds the runs of. A rerun with other settings would mix
    two sweeps beside one ``summary.csv``, so it is refused, unless
    ``replace`` removes the other sweep's files first.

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
    identity = hashlib.sha256(json.dumps(scenario.raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
    try:
        old = json.loads(manifest.read_text())
        if not (isinstance(old, dict) and isinstance(old.get("name"), str)):
            raise ValueError("not a sweep.json")
    except FileNotFoundError:
        old = None
    except (OSError, ValueError):
        old = {"name": "", "identity": "unreadable"}
    if old is not None and old.get("identity") != identity:
        why = (f"they differ in {', '.join(_differences(old['raw'], scenario.raw))}"
               if isinstance(old.get("raw"), dict) else "its sweep.json cannot be read")
        if not replace:
            other = f"sweep {old['name']!r}" if old["name"] else "another sweep"
            raise FlexcosimError(f"{out_dir} holds the runs of {other} made with other settings "
                                 f"({why}); run into a new folder with --out NEW_DIR, "
                                 f"or replace this one with --replace")
        name = old.get("name", "")
        # its runs are <name>-<i> (a scenario without [sweep] runs as <name>), their files <run>.csv, .json,
        # .units.json; without a readable name, the runs are those whose JSON flexcosim wrote (a spec_hash)
        def run_of(path):
            return path.name.removesuffix(".units.json") if path.name.endswith(".units.json") else path.stem

        stale = [p for p in Path(out_dir).iterdir() if p.name in ("summary.csv", f"{name}_metrics.png")
                 or (p.suffix in (".csv", ".json", ".png")
                     and ((name and (run_of(p) == name or run_of(p).startswith(f"{name}-")))
                          or (not name and _is_run(p.with_name(f"{run_of(p)}.json")))))]
        for path in stale:
            path.unlink()
        log(f"{scenario.name}: replaced {len(stale)} files of sweep {name!r} in {out_dir}")
    if old is None or old.get("identity") != identity:
        record = dict(name=scenario.name, identity=identity, source=scenario.source, raw=scenario.raw)
        _atomic_write(manifest, lambda h: json.dump(record, h, indent=2, default=str))
    return old is not None and old.get("identity") != identity


def sweep(scenario, out_dir, fmu_dir="build/fmus", jobs=1, log=print, executor=None, replace=False):
    """Run every point of a scenario's sweep, skipping finished ones; write ``summary.csv``.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario with a ``[sweep]``.
    out_dir : path-like
        Folder for every run's CSV and JSON, ``summary.csv`` and ``<name>_metrics.png``.
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built here if missing or stale).
    jobs : int
        Worker processes of the default executor.
    log : callable
        Called with one line: how many runs, how many finished, how many to run.
    executor : concurrent.futures.Executor, optional
        Run on this executor (not shut down) instead of a spawned process pool of ``jobs`` workers.
    replace : bool
        Replace the runs of another sweep found in ``out_dir`` (see :func:`claim_folder`).

    Returns
    -------
    pandas.DataFrame
        As :func:`summarize`.

    Raises
    ------
    FlexcosimError
        A scenario, FMU or output-folder problem, before any run starts; or a run's error.
    """
    from tqdm import tqdm

    planned = plan(scenario, out_dir, fmu_dir)  # pure: a bad value fails here, before anything is written
    if claim_folder(scenario, out_dir, replace, log):
        planned = plan(scenario, out_dir, fmu_dir)  # the other sweep's runs are gone
    remove_leftovers(out_dir)
    points = [validate(s.raw, s.source) for s in planned.specs]
    for point in {(p.plant.fmu, p.controller.fmu, p.fmi_version): p for p in points}.values():
        fmu_files(point, fmu_dir)  # build once per set of FMUs, before the workers start
    pending = planned.pending
    log(f"{scenario.name}: {len(planned.specs)} runs, {len(planned.finished)} already finished, "
        f"{len(pending)} to run")
    done = []
    if pending:
        pool = executor or concurrent.futures.ProcessPoolExecutor(
            max_workers=max(1, jobs), mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init)
        abort = None if executor else lambda: _kill(pool)  # our own workers stop now, not after their runs
        with interrupts.deferred() as stop, tqdm(total=len(pending), desc=scenario.name, unit="run") as bar:
            done = execute(pending, pool, lambda _: bar.update(), stop, abort)
        if executor is None:  # a caller's executor stays open
            pool.shutdown()
    return summarize(scenario, planned, done)


def _kill(pool):
    """Kill a process pool's workers at once; a killed run leaves no JSON, so it is never taken as finished.

    The pool then fails its pending futures itself; waiting for that before they
    are cancelled avoids Python 3.11's InvalidStateError on cancelled futures.
    """
    for process in list((pool._processes or {}).values()):  # the executor has no public handle on them
        process.kill()
    pool.shutdown(wait=True)


def _sweep_figures(scenario, summary, out_dir):
    keys = [k for k, _ in scenario.sweep]
    numeric = [k for k in keys if pd.api.types.is_numeric_dtype(summary[k])]
    if not numeric:
        return
    x, others = numeric[0], [k for k in keys if k != numeric[0]]
    shown = [m for m in ("final_error_l1", "final_error_l2", "iae_l1", "tv_i_m1", "chatter_i_m1", "chatter_i_m2",
                         "h_zeta_max_increase", "activity_ratio") if m in summary]
    plots.sweep_metrics(summary, x, shown, out_dir / f"{scenario.name}_metrics.png", group=others or None)
