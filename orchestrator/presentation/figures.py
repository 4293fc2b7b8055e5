"""The figures drawn beside a run's, a sweep's and a study's files, as the layers below ask for them.

A run (:func:`orchestrator.cosim.runs.run`) and the studies
(:mod:`orchestrator.studies`) know where their figures go and when, but not
how to draw: they are given a :class:`Figures`, and call it once their data
are written. Each method returns what failed by file name, so that a figure
that fails loses no data and is reported beside it.
"""
import pandas as pd

from fmus.parameters import describe

from .. import registry
from ..cosim import metrics
from ..errors import FlexcosimError
from ..studies.folders import figure_file
from . import plots

#: The metrics drawn in a Monte Carlo study's histograms and scatter plots.
MONTECARLO_SHOWN = ("final_error_l1", "final_error_l2", "iae_l1", "iae_l2", "tv_i_m1", "tv_i_m2",
                    "h_zeta_max_increase", "activity_ratio")
#: The metrics drawn against a sweep's first numeric key.
SWEEP_SHOWN = ("final_error_l1", "final_error_l2", "iae_l1", "tv_i_m1", "chatter_i_m1", "chatter_i_m2",
               "h_zeta_max_increase", "activity_ratio")


def _drawn(drawings):
    """Draw each ``path -> draw`` in turn; ``{file name: "<error type>: <message>"}`` of those that failed."""
    failed = {}
    for path, draw in drawings.items():
        try:
            draw(path)
        except Exception as error:  # noqa: BLE001 - reported by name, the data kept
            failed[path.name] = f"{type(error).__name__}: {error}"
    return failed


class Figures:
    """Draws the figures of runs and studies: a run's in ``figure_format``, a study's as PNG.

    Parameters
    ----------
    figure_format : {"png", "svg", "pdf"}
        The format of a run's figures.

    Raises
    ------
    FlexcosimError
        An unknown format (before anything runs).
    """

    def __init__(self, figure_format="png"):
        if figure_format not in plots.FORMATS:
            raise FlexcosimError(f"figure format {figure_format!r}: expected one of {', '.join(plots.FORMATS)}")
        self.figure_format = figure_format

    def run(self, res, resolved, out_dir):
        """A run's positions and control figures, ``<name>_positions.<fmt>`` and ``<name>_control.<fmt>``.

        A figure of columns that the scenario does not record (``record``) is left out, and
        ``res.info["figures_left_out"]`` says why.

        Parameters
        ----------
        res : Results
            The run, ``info["q_ref"]`` set.
        resolved : Resolved
            Its resolved scenario (the controller's saturation bounds are drawn).
        out_dir : pathlib.Path

        Returns
        -------
        dict
            File name -> what failed.
        """
        q_ref, fmt = res.info["q_ref"], self.figure_format
        drawings = {f"{res.name}_positions.{fmt}": (plots.POSITIONS, lambda path: plots.positions(res, path, q_ref)),
                    f"{res.name}_control.{fmt}": (plots.CONTROL,
                                                  lambda path: plots.control(res, path, resolved.saturation_bounds))}
        left_out, drawn = {}, {}
        for file_name, (columns, draw) in drawings.items():
            missing = [c for c in columns if c not in res.table]
            if missing:  # the scenario records other variables: said in the JSON, not an error
                left_out[file_name] = f"not recorded: {', '.join(missing)}"
            else:
                drawn[out_dir / file_name] = draw
        if left_out:
            res.info["figures_left_out"] = left_out
        return _drawn(drawn)

    def sweep(self, scenario, summary, path):
        """The sweep's metrics against its first numeric key (grouped by the others), if it has one.

        Parameters
        ----------
        scenario : Scenario
            The swept scenario.
        summary : pandas.DataFrame
            As ``summary.csv``.
        path : pathlib.Path
            The figure's file.
        """
        keys = [k for k, _ in scenario.sweep]
        numeric = [k for k in keys if pd.api.types.is_numeric_dtype(summary[k])]
        if not numeric:
            return
        x, others = numeric[0], [k for k in keys if k != numeric[0]]
        shown = [m for m in SWEEP_SHOWN if m in summary]
        units = {m: metrics.unit(m) for m in shown}
        units[x] = key_unit(scenario, x)
        plots.sweep_metrics(summary, x, shown, path, group=others or None, units=units)

    def montecarlo(self, scenario, table, out_dir):
        """A study's histograms and scatter plots, ``<name>_histograms.png`` and ``<name>_scatter.png``.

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
            File name -> what failed (empty if none).
        """
        completed = table[table["outcome"] == "completed"]
        ran = table[table["outcome"].isin(("completed", "diverged"))]
        shown = [m for m in MONTECARLO_SHOWN if m in table]
        if not shown or ran.empty:
            return {}
        keys, name = scenario.montecarlo.keys, scenario.name
        return _drawn({out_dir / figure_file(name, "histograms"): lambda p: plots.histograms(completed, shown, p),
                       out_dir / figure_file(name, "scatter"): lambda p: plots.scatter_grid(ran, keys, shown, p)})

    def hardware_study(self, summary, path):
        """The hardware study's chatter and final error against the step (:func:`plots.hardware_study`)."""
        plots.hardware_study(summary, path)


def key_unit(scenario, key):
    """The unit of a swept dotted key: a time [s], a parameter of a registered model (its unit), else ''.

    Parameters
    ----------
    scenario : Scenario
    key : str
        A dotted key, e.g. ``"controller.parameters.alpha_m1"``.

    Returns
    -------
    str
    """
    if key in ("stop_time", "start_time", "output_interval") or key.endswith(".step"):
        return "s"
    name, _, rest = key.partition(".parameters.")
    model = registry.model(scenario.component(name).fmu) if rest and name in scenario.names else None
    units = {n: u for cls in (model.parameter_classes if model else ()) for n, _, u, _ in describe(cls)}
    return units.get(rest, "")
