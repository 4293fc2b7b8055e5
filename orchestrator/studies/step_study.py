"""The sampling study: observed convergence of each swept run against the sampled-data prediction."""
import pandas as pd

from ..analysis import sampled_data as analysis
from ..cosim.resolve import resolve
from ..cosim.scenario import expand


def compare(study, summary):
    """One row per run: the swept values, the predicted spectral radius and both verdicts.

    Each run is analysed at its own step (:func:`orchestrator.analysis.sampled_data.analyze`);
    ``max_stable_step`` is scanned once per controller, observer_method and
    loop timing (algorithm, command, measurement and computation delays), at
    the first run of that group.

    Parameters
    ----------
    study : Scenario
        The swept scenario (its ``[sweep]`` expanded by
        :func:`orchestrator.cosim.scenario.expand`).
    summary : pandas.DataFrame
        The sweep's summary (:func:`orchestrator.studies.sweeps.sweep`):
        one row per ``run`` with ``converging``, ``activity_ratio``,
        ``final_error_l1`` and ``final_error_l2``.

    Returns
    -------
    pandas.DataFrame
        In sweep order: ``run``, ``controller``, ``observer_method``,
        ``step`` (controller step [s]), ``spectral_radius``,
        ``predicted_stable`` (radius < 1), ``converging`` (observed),
        ``activity_ratio``, ``final_error_l1``, ``final_error_l2`` [rad],
        ``max_stable_step`` [s] (None: stable over the whole scan) and
        ``agree`` (prediction equals observation).

    Raises
    ------
    ScenarioError
        A run does not use flexcosim's own plant and controller.
    KeyError
        A run of the study is missing from ``summary``.
    """
    rows, limits_by_group = [], {}
    observed = summary.set_index("run")
    for values, point in expand(study):
        resolved = resolve(point)
        result = analysis.analyze(resolved, scan=False)
        group = (point.controller.fmu, result["observer_method"], result["algorithm"], result["command_delay"],
                 result["measurement_delay"], result["computation_delay"])
        if group not in limits_by_group:  # the same for every step of a group: scan once
            limits_by_group[group] = analysis.analyze(resolved)["max_stable_step"]
        run = observed.loc[point.name]
        rows.append(dict(run=point.name, controller=point.controller.fmu, observer_method=result["observer_method"],
                         step=point.controller.step, spectral_radius=result["spectral_radius"],
                         predicted_stable=result["spectral_radius"] < 1.0, converging=bool(run["converging"]),
                         activity_ratio=run["activity_ratio"], final_error_l1=run["final_error_l1"],
                         final_error_l2=run["final_error_l2"], max_stable_step=limits_by_group[group]))
    table = pd.DataFrame(rows)
    table["agree"] = table["predicted_stable"] == table["converging"]
    return table


def limits(table):
    """Per controller and observer_method: the predicted limit and where the runs stop converging.

    On the swept grid, the first step predicted unstable (spectral radius >= 1)
    must be the first step at which a run stops converging. ``max_stable_step``,
    the first crossing of the radius over 1, may lie below the last converging
    grid step when the radius is not monotonic (an unstable window between
    grid points); ``window_below_grid`` flags that case for a probe run.

    Parameters
    ----------
    table : pandas.DataFrame
        The rows of :func:`compare`.

    Returns
    -------
    pandas.DataFrame
        One row per controller and ``observer_method``, in order of first
        appearance: ``max_stable_step``, ``last_converging_step`` (the
        largest grid step below the first non-converging one, or the largest
        grid step when every run converges),
        ``first_non_converging_step``, ``first_predicted_unstable_step``
        (steps [s], None when there is none), ``agree`` (those two first
        steps are equal), ``runs_agreeing`` (``"k/n"`` of :func:`compare`'s
        ``agree``) and ``window_below_grid`` (bool).
    """
    rows = []
    for (controller, method), part in table.groupby(["controller", "observer_method"], sort=False):
        part = part.sort_values("step")
        failing = part[~part["converging"]]
        unstable = part[~part["predicted_stable"]]
        first_fail = float(failing["step"].iloc[0]) if len(failing) else None
        first_unstable = float(unstable["step"].iloc[0]) if len(unstable) else None
        before = part[part["step"] < first_fail] if first_fail else part
        last_ok = float(before["step"].iloc[-1]) if len(before) else None
        predicted = part["max_stable_step"].iloc[0]
        rows.append(dict(controller=controller, observer_method=method, max_stable_step=predicted,
                         last_converging_step=last_ok, first_non_converging_step=first_fail,
                         first_predicted_unstable_step=first_unstable, agree=first_fail == first_unstable,
                         runs_agreeing=f"{int(part['agree'].sum())}/{len(part)}",
                         window_below_grid=bool(predicted is not None and last_ok is not None
                                                and predicted < last_ok)))
    return pd.DataFrame(rows)


def probe_steps(study, bounds, factor=1.1):
    """For each unstable window between grid points: a point of the study at factor x max_stable_step.

    Parameters
    ----------
    study : Scenario
        The swept scenario that :func:`compare` was given.
    bounds : pandas.DataFrame
        The rows of :func:`limits`; those with ``window_below_grid`` are probed.
    factor : float
        The probe's step relative to ``max_stable_step``.

    Returns
    -------
    list of tuple
        ``(controller, observer_method, step, base)`` per window: ``step`` [s]
        is ``factor * max_stable_step`` rounded to a multiple of the plant
        step, ``base`` the study's last run (a :class:`Scenario`) with that
        controller and observer method, to be run with its controller step
        set to ``step``.
    """
    probes = []
    points = {(p.controller.fmu, analysis.loop_parameters(resolve(p))[3].observer_method): p
              for _, p in expand(study)}
    for row in bounds[bounds["window_below_grid"]].itertuples():
        base = points[(row.controller, row.observer_method)]
        step = round(row.max_stable_step * factor / base.plant.step) * base.plant.step
        probes.append((row.controller, row.observer_method, step, base))
    return probes
