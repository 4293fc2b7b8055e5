"""How far the batch engine's runs are from the FMU co-simulation's: a few runs of every batch study, run both ways.

A study on the batch engine reruns some of its runs (``crosscheck``, by
default :data:`DEFAULT_RUNS`) through the FMU co-simulation, and compares
each with the same run on the batch engine, row by row: the largest
difference of any angle of the plant over the whole run, and whether both
ended the same way (completed, or diverged at the same time). The batch
engine evaluates the FMUs' own functions, so the difference is 0 where the
FMUs and the compiled loop round alike; a difference above :data:`TOLERANCE`
or another ending fails the study (:class:`EnginesDisagree`), naming the runs.
"""
import concurrent.futures
import contextlib
import dataclasses
import math

import numpy as np

from fmus.signals import ANGLES

from ..errors import EnginesDisagree, FlexcosimError
from . import engines, execute

#: Runs of a study that are run both ways, by default.
DEFAULT_RUNS = 3
#: The largest difference of a plant angle [rad] that counts as agreement.
TOLERANCE = 1e-8


def check_count(count):
    """Refuse a number of runs to cross-check that is not a whole number >= 0.

    Parameters
    ----------
    count : int

    Raises
    ------
    FlexcosimError
        Naming ``--crosscheck`` and the value.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise FlexcosimError(f"--crosscheck {count!r}: expected a whole number of runs >= 0 (0 checks none)")


def chosen(names, count):
    """Which of a study's runs to check: ``count`` of them, spread evenly, the first and the last among them.

    Parameters
    ----------
    names : sequence
        The runs, in the study's order (only how many there are matters).
    count : int

    Returns
    -------
    list of int
        Indices into ``names``.
    """
    n = len(names)
    if count <= 0 or n == 0:
        return []
    if count >= n:
        return list(range(n))
    return sorted({round(k * (n - 1) / (count - 1)) for k in range(count)}) if count > 1 else [0]


def _angles(table, plant):
    return [f"{plant}.{s.name}" for s in ANGLES if f"{plant}.{s.name}" in table]


def _run_each(specs, engine, executor, stop, backend):
    """Each spec's Results (its table kept) on ``engine``, through ``executor``; a run that failed: its message."""
    found = {}

    def keep(spec, outcome):
        found[spec.name] = f"failed: {outcome}" if isinstance(outcome, FlexcosimError) else outcome[0]
        return spec.name

    execute.execute([dataclasses.replace(spec, table=True) for spec in specs], executor, stop=stop,
                    abort=backend.abort, lost=backend.lost, engine=engine, keep=keep)
    return found


def compare(specs, backend, stop=None, plant="plant"):
    """Run each spec on both engines, through the study's executor, and compare the two runs row by row.

    The runs go to the study's workers (the batch engine's loop is loaded there, and the FMU runs
    go in parallel); their tables come back to be compared and are not written.

    Parameters
    ----------
    specs : sequence of RunSpec
        Runs of flexcosim's own models.
    backend : Backend
        The study's (:func:`orchestrator.execution.executors.open_backend`); one without an executor
        (every run of the study was finished before) runs them on a thread of this process.
    stop : StopRequest, optional
        As for :func:`orchestrator.execution.execute.execute`.
    plant : str
        The plant's component name.

    Returns
    -------
    dict
        ``runs``: per run its ``name``, ``largest_difference_rad`` (over every recorded angle of the
        plant and every row; inf where the tables cannot be compared), both ``status`` es and
        ``agree``; ``largest_difference_rad`` over all; ``tolerance_rad``; ``agree``.

    Raises
    ------
    Interrupted
        A stop signal arrived.
    WorkerLost
        A worker died under a run.
    """
    if not specs:
        return dict(runs=[], largest_difference_rad=0.0, tolerance_rad=TOLERANCE, agree=True)
    with contextlib.ExitStack() as stack:
        executor = backend.executor or stack.enter_context(concurrent.futures.ThreadPoolExecutor(1))
        batch = _run_each(specs, dataclasses.replace(engines.BATCH, chunk_size=len(specs)), executor, stop, backend)
        fmu = _run_each(specs, engines.FMU, executor, stop, backend)
    checked = [_compared(spec.name, batch[spec.name], fmu[spec.name], plant) for spec in specs]
    largest = max((c["largest_difference_rad"] for c in checked), default=0.0)
    return dict(runs=checked, largest_difference_rad=largest, tolerance_rad=TOLERANCE,
                agree=all(c["agree"] for c in checked))


def _compared(name, b, f, plant):
    """One run's entry of :func:`compare` (``b``, ``f``: its Results on each engine, or a failure's message)."""
    status_b, status_f = (r if isinstance(r, str) else r.status for r in (b, f))
    difference = math.inf
    if not isinstance(b, str) and not isinstance(f, str):
        columns = _angles(f.table, plant)
        if len(f.table) == len(b.table) and len(f.table) and columns:
            difference = float(np.max(np.abs(f.table[columns].to_numpy() - b.table[columns].to_numpy())))
    return dict(name=name, largest_difference_rad=difference, status_batch=status_b, status_fmu=status_f,
                agree=difference <= TOLERANCE and status_b == status_f)


def require(result, study):
    """Raise :class:`EnginesDisagree` naming the runs that differ, if any do.

    Parameters
    ----------
    result : dict
        From :func:`compare`.
    study : str
        The study's name, for the message.

    Raises
    ------
    EnginesDisagree
    """
    bad = [c for c in result["runs"] if not c["agree"]]
    if bad:
        named = "; ".join(f"{c['name']}: largest difference {c['largest_difference_rad']:.3g} rad, batch "
                          f"{c['status_batch']!r}, FMU {c['status_fmu']!r}" for c in bad)
        raise EnginesDisagree(f"{study}: the batch engine and the FMU co-simulation disagree beyond "
                              f"{TOLERANCE:g} rad on {len(bad)} of {len(result['runs'])} runs checked ({named})")
