"""The Python API for notebooks and scripts: load a scenario, override keys, run, sweep, Monte Carlo, analyze, paper.

Each function takes a validated :class:`~orchestrator.cosim.scenario.Scenario`
and resolves its parameters once (:func:`orchestrator.cosim.resolve.resolve`),
so bad input raises the same :class:`~orchestrator.errors.FlexcosimError`
that the command line prints. Heavy modules are imported on first use.
"""
from pathlib import Path


def _fmu_dir(fmu_dir):
    """``fmu_dir``, or the default: ``build/fmus`` in a checkout, else a per-user cache."""
    from .fmu.build import default_fmu_dir

    return default_fmu_dir() if fmu_dir is None else fmu_dir


def load(path, overrides=None):
    """Read and validate a scenario file, with optional overrides.

    Parameters
    ----------
    path : path-like
        A scenario TOML file.
    overrides : dict, optional
        Dotted keys and their values, e.g. ``{"controller.step": 0.01}``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Every problem of the file or of the overrides, each naming the key.
    """
    from .cosim.resolve import resolve
    from .interop.sources import load as load_file

    scenario = load_file(path)
    if overrides:
        return override(scenario, overrides)  # validates and resolves the result
    resolve(scenario)
    return scenario


def override(scenario, values):
    """A copy of a scenario with dotted keys set, validated and resolved again.

    Parameters
    ----------
    scenario : Scenario
    values : dict
        Dotted keys and their values, e.g. ``{"controller.parameters.observer_method": "euler"}``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        An override that makes the scenario invalid.
    """
    from .cosim.resolve import resolve
    from .cosim.overrides import apply
    from .cosim.scenario import validate

    raw = scenario.raw
    for key, value in values.items():
        raw = apply(raw, key, value)
    changed = validate(raw, scenario.source)
    resolve(changed)
    return changed


def run(scenario, out=None, fmu_dir=None, figures=True, figure_format="png", table_format="csv", engine="fmu"):
    """Run one scenario as a co-simulation.

    Parameters
    ----------
    scenario : Scenario
    out : path-like, optional
        Folder for the table, ``<name>.units.json``, ``<name>.json`` and (with
        ``figures``) the figures; None writes nothing.
    fmu_dir : path-like, optional
        Where flexcosim's own FMUs are built (built there if missing); default ``build/fmus`` in a checkout, else a per-user cache.
    figures : bool
        Write the figures when ``out`` is given.
    figure_format : {"png", "svg", "pdf"}
        Their format: ``<name>_positions.<figure_format>``, ``<name>_control.<figure_format>``.
    table_format : {"csv", "parquet"}
        The table's file in ``out``: ``<name>.csv``, or ``<name>.parquet`` (pyarrow, units in its metadata).
    engine : {"fmu", "batch"}
        The FMU co-simulation, or the batch engine (the same table, for comparison).

    Returns
    -------
    Results
        ``table`` is a DataFrame with one column per signal and
        ``table.attrs["units"]`` mapping each column to its unit;
        ``info["metrics"]`` holds the run's metrics.

    Raises
    ------
    FlexcosimError
        A scenario, FMU or output-folder problem.
    """
    from .cosim import interrupts, metrics, runs
    from .cosim.resolve import resolve
    from .presentation.figures import Figures

    resolved = resolve(scenario)
    fmu_dir = _fmu_dir(fmu_dir)
    simulator = runs.simulate
    if engine == "batch":
        from .batch.runs import simulate_one as simulator
        from .cosim.resolve import with_own_models

        resolved = with_own_models(resolved)
    elif engine != "fmu":
        from .errors import FlexcosimError

        raise FlexcosimError(f"engine {engine!r}: expected fmu or batch")
    if out is not None:
        drawer = Figures(figure_format) if figures else None
        return runs.run(resolved, out, fmu_dir, drawer, table_format, simulator)[0]
    with interrupts.deferred() as stop:  # Ctrl-C between samples
        res = simulator(resolved, fmu_dir, stop)
    res.info["metrics"] = metrics.compute(res, res.info["q_ref"], resolved.controller_model)
    return res


def sweep(scenario, out, fmu_dir=None, jobs=None, cluster=None, scheduler=None, table_format="csv", engine="auto",
          crosscheck=3):
    """Run every point of a scenario's ``[sweep]``, resuming finished runs.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a ``[sweep]`` table.
    out : path-like
        Folder for one table and JSON per run, ``summary.csv`` and the figure.
    fmu_dir : path-like, optional
        Where flexcosim's own FMUs are built; default ``build/fmus`` in a checkout, else a per-user cache.
    jobs : int, optional
        Parallel worker processes: local ones (None: 1), or those of ``cluster="local"`` (None:
        one per core); not with ``scheduler``.
    cluster : str, optional
        ``"local"``: run on a Dask ``LocalCluster`` started for the sweep.
    scheduler : str, optional
        Run on the Dask cluster whose scheduler is at this address, e.g. ``"tcp://10.0.0.5:8786"``.
    table_format : {"csv", "parquet"}
        Each run's table: ``<run>.csv`` or ``<run>.parquet``.
    engine : {"auto", "batch", "fmu"}
        What runs them: the batch engine, the FMU co-simulation, or the batch engine wherever it runs
        the scenario (``engine.json`` in ``out`` says which ran, and why).
    crosscheck : int
        On the batch engine, this many runs also run on the FMUs and are compared.

    Returns
    -------
    pandas.DataFrame
        One row per run: the swept values, the status and the metrics.

    Raises
    ------
    FlexcosimError
        A bad value in any run (named), an FMU, output-folder or cluster problem.
    """
    from .presentation.figures import Figures
    from .studies import sweeps

    return sweeps.sweep(scenario, out, _fmu_dir(fmu_dir), _jobs(jobs, cluster, scheduler),
                        log=lambda line: None, cluster=cluster, scheduler=scheduler, table_format=table_format,
                        figures=Figures(), engine=engine, crosscheck=crosscheck)


def _jobs(jobs, cluster, scheduler):
    return 1 if jobs is None and cluster is None and scheduler is None else jobs


def montecarlo(scenario, out, samples=None, seed=None, fmu_dir=None, jobs=None, cluster=None, scheduler=None,
               tables=False, table_format="csv", engine="auto", crosscheck=3):
    """Sample a scenario's ``[montecarlo]`` distributions and run every sample, resuming finished ones.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a ``[montecarlo]`` table.
    out : path-like
        Folder for each sample's JSON, ``montecarlo.csv``, ``montecarlo.json`` and the figures.
    samples, seed : int, optional
        N and the seed; default those of the ``[montecarlo]`` table. Sample i is the same
        whatever N and ``jobs``.
    fmu_dir : path-like, optional
        Where flexcosim's own FMUs are built; default ``build/fmus`` in a checkout, else a per-user cache.
    jobs, cluster, scheduler
        Where the runs execute, as for :func:`sweep`.
    tables : bool
        Keep each sample's table (``<run>.csv`` or ``<run>.parquet``, see ``table_format``) as well as its metrics.
    table_format : {"csv", "parquet"}
        The tables' format with ``tables``: ``<run>.csv`` or ``<run>.parquet``.
    engine : {"auto", "batch", "fmu"}
        As for :func:`sweep`; ``statistics["engine"]`` says which ran, and why.
    crosscheck : int
        As for :func:`sweep`; ``statistics["engine"]["crosscheck"]`` holds the comparison.

    Returns
    -------
    Study
        ``table`` (a DataFrame, as ``montecarlo.csv``) and ``statistics`` (as ``montecarlo.json``).

    Raises
    ------
    FlexcosimError
        Bad input (a ``[montecarlo]`` key, N, the seed), an FMU, output-folder or cluster problem.
    """
    from .presentation.figures import Figures
    from .studies import montecarlo as studies

    return studies.montecarlo(scenario, out, _fmu_dir(fmu_dir), samples, seed,
                              jobs=_jobs(jobs, cluster, scheduler), cluster=cluster, scheduler=scheduler, tables=tables,
                              log=lambda line: None, table_format=table_format, figures=Figures(), engine=engine,
                              crosscheck=crosscheck)


def analyze(scenario, scan=True):
    """The linear sampled-data analysis of a scenario's loop at the set point.

    Parameters
    ----------
    scenario : Scenario
        A scenario with flexcosim's own plant and controller.
    scan : bool
        Search for ``max_stable_step``.

    Returns
    -------
    dict
        Gain conditions, eigenvalues, ``hurwitz``, ``spectral_radius`` at the
        controller step and ``max_stable_step`` [s]; see
        :func:`orchestrator.analysis.sampled_data.analyze`.

    Raises
    ------
    ScenarioError
        Bad parameters, or models that the analysis does not know.
    """
    from .analysis.sampled_data import analyze as analyze_resolved
    from .cosim.resolve import resolve

    return analyze_resolved(resolve(scenario), scan)


def paper(out, fmu_dir=None, jobs=2, scenarios_dir=None, log=None):
    """Run the paper's experiments, the step study and the hardware study, and write ``out/report.md``.

    Parameters
    ----------
    out : path-like
        Output folder (created if missing): every run's table, JSON and figures, the studies'
        folders, ``step_study_comparison.csv`` and ``report.md``.
    fmu_dir : path-like, optional
        Where flexcosim's own FMUs are built; default ``build/fmus`` in a checkout, else a per-user cache.
    jobs : int
        Parallel runs of the studies.
    scenarios_dir : path-like, optional
        The folder of the paper's scenario files (default: the checkout's ``scenarios/``).
    log : callable, optional
        Called with one progress line per experiment and per study.

    Returns
    -------
    pathlib.Path
        The path of ``report.md``.

    Raises
    ------
    FlexcosimError
        A scenario is missing or invalid, or an FMU or output-folder problem.
    """
    from .presentation import report
    from .presentation.figures import Figures
    from .studies import paper as studies

    found = studies.paper(out, _fmu_dir(fmu_dir), jobs, scenarios_dir, log or (lambda line: None), Figures())
    return report.write(found, Path(out))
