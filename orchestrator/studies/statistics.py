"""The statistics of a Monte Carlo study's table (:mod:`orchestrator.studies.montecarlo`).

Every statistic is taken over finite values only, so none is NaN: a metric
whose completed runs gave no finite value has ``n = 0`` and null quantiles,
and its non-finite values are counted (``not_finite``), not used.
"""
import numpy as np
import pandas as pd

OUTCOMES = ("completed", "diverged", "failed", "rejected")
QUANTILES = {"q05": 0.05, "q50": 0.5, "q95": 0.95}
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
