"""The statistics and figures of a Monte Carlo study's table (:mod:`orchestrator.experiments.montecarlo`).

Every statistic is taken over finite values only, so none is NaN: a metric
whose completed runs gave no finite value has ``n = 0`` and null quantiles,
and its non-finite values are counted (``not_finite``), not used.
"""
import numpy as np
import pandas as pd

from . import plots

OUTCOMES = ("completed", "diverged", "failed", "rejected")
QUANTILES = {"q05": 0.05, "q50": 0.5, "q95": 0.95}
#: The metrics drawn in the figures.
SHOWN = ("final_error_l1", "final_error_l2", "iae_l1", "iae_l2", "tv_i_m1", "tv_i_m2", "h_zeta_max_increase",
         "activity_ratio")
_NOT_STATISTICS = ("converging", "diverged", "diverged_at")


def statistics(table, montecarlo_table, seed):
    """The statistics of a study's table, NaN-free (``montecarlo.json``).

    Parameters
    ----------
    table : pandas.DataFrame
        As ``montecarlo.csv``.
    montecarlo_table : MonteCarlo
        The scenario's ``[montecarlo]`` table (its keys and settings are recorded).
    seed : int

    Returns
    -------
    dict
        ``settings``, ``counts`` (per outcome), ``converging`` (``probability`` = converging /
        ``of``, completed and diverged runs; None when none ran), ``rejected_by_key`` and
        ``metrics`` (per metric: ``n``, ``not_finite``, ``q05``, ``q50``, ``q95``, ``mean``,
        ``min``, ``max`` over the completed runs' finite values; None where ``n`` is 0).
    """
    counts = {o: int((table["outcome"] == o).sum()) for o in OUTCOMES}
    ran = table[table["outcome"].isin(("completed", "diverged"))]
    converging = int((ran["converging"] == True).sum()) if "converging" in ran else 0  # noqa: E712 - NaN-safe
    by_key = {}
    for reason in table.loc[table["outcome"] == "rejected", "status"]:
        key = reason.removeprefix("rejected: ").split(":", 1)[0]
        by_key[key] = by_key.get(key, 0) + 1
    completed = table[table["outcome"] == "completed"]
    skip = {"sample", "run", "outcome", "status", *montecarlo_table.keys, *_NOT_STATISTICS}
    found = {}
    for column in (c for c in table.columns if c not in skip):
        values = pd.to_numeric(completed[column], errors="coerce").to_numpy(dtype=float)
        finite = values[np.isfinite(values)]
        summary = dict(n=int(finite.size), not_finite=int(values.size - finite.size))
        for name, q in QUANTILES.items():
            summary[name] = float(np.quantile(finite, q)) if finite.size else None
        summary.update(mean=float(finite.mean()) if finite.size else None,
                       min=float(finite.min()) if finite.size else None,
                       max=float(finite.max()) if finite.size else None)
        found[column] = summary
    settings = dict(samples=len(table), seed=seed, sampling=montecarlo_table.sampling,
                    distributions={k: d.describe() for k, d in montecarlo_table.distributions})
    if montecarlo_table.sampling == "lhs":
        settings["block"] = montecarlo_table.block
    return dict(settings=settings, counts=counts,
                converging=dict(probability=converging / len(ran) if len(ran) else None, converging=converging,
                                of=len(ran)),
                rejected_by_key=by_key, metrics=found)


def figures(scenario, table, out_dir):
    """The histograms and the scatter plots of a study, written atomically.

    Parameters
    ----------
    scenario : Scenario
        The study's scenario (its name names the files, its ``[montecarlo]`` keys the columns).
    table : pandas.DataFrame
        As ``montecarlo.csv``.
    out_dir : pathlib.Path
        The study's folder.

    Returns
    -------
    dict
        File name -> ``"<error type>: <message>"`` of each figure that failed (empty if none).
    """
    completed = table[table["outcome"] == "completed"]
    ran = table[table["outcome"].isin(("completed", "diverged"))]
    shown = [m for m in SHOWN if m in table]
    failed = {}
    if not shown or ran.empty:
        return failed
    drawings = {f"{scenario.name}_histograms.png": lambda path: plots.histograms(completed, shown, path),
                f"{scenario.name}_scatter.png": lambda path: plots.scatter_grid(ran, scenario.montecarlo.keys,
                                                                                shown, path)}
    for file_name, draw in drawings.items():
        try:
            draw(out_dir / file_name)
        except Exception as error:  # noqa: BLE001 - reported by name, the table and statistics kept
            failed[file_name] = f"{type(error).__name__}: {error}"
    return failed
