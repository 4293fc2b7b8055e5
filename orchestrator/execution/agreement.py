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
import math

import numpy as np

from fmus.signals import ANGLES

from ..batch import runs as batch_runs
from ..cosim import runs
from ..errors import EnginesDisagree

#: Runs of a study that are run both ways, by default.
DEFAULT_RUNS = 3
#: The largest difference of a plant angle [rad] that counts as agreement.
TOLERANCE = 1e-8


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


def compare(points, fmu_dir, plant="plant"):
    """Run each resolved run on both engines and compare them.

    Parameters
    ----------
    points : sequence of Resolved
        Runs of flexcosim's own models.
    fmu_dir : path-like
        Where the FMUs are built.
    plant : str
        The plant's component name.

    Returns
    -------
    dict
        ``runs``: per run its ``name``, ``largest_difference_rad`` (over every recorded angle of the
        plant and every row), both ``status`` es and ``agree``; ``largest_difference_rad`` over all;
        ``tolerance_rad``; ``agree``.
    """
    checked = []
    for resolved in points:
        b, f = batch_runs.simulate_one(resolved), runs.simulate(resolved, fmu_dir)
        columns = _angles(f.table, plant)
        same_rows = len(f.table) == len(b.table)
        difference = (float(np.max(np.abs(f.table[columns].to_numpy() - b.table[columns].to_numpy())))
                      if same_rows and len(f.table) and columns else math.inf)
        agree = same_rows and difference <= TOLERANCE and b.status == f.status
        checked.append(dict(name=resolved.scenario.name, largest_difference_rad=difference, status_batch=b.status,
                            status_fmu=f.status, agree=agree))
    largest = max((c["largest_difference_rad"] for c in checked), default=0.0)
    return dict(runs=checked, largest_difference_rad=largest, tolerance_rad=TOLERANCE,
                agree=all(c["agree"] for c in checked))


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
