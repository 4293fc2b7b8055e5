"""A figure of an existing result (``flexcosim plot``): chosen columns against time, one panel per unit.

The result is ``<name>.csv`` or ``<name>.parquet``. Each panel's axis names its
quantity and unit, read from ``<name>.units.json``
(else the ``units`` of ``<name>.json``); a column of no known unit gets a panel
labelled "(unit unknown)", never a guessed unit.
"""
import difflib
import json
from pathlib import Path

from ..errors import FlexcosimError
from . import plots

#: The quantity an axis of each unit shows.
QUANTITIES = {"rad": "angle", "rad/s": "angular rate", "rad/s2": "angular acceleration", "A": "current",
              "V": "voltage", "N.m": "torque", "N m": "torque", "J": "energy", "W": "power", "s": "time",
              "1": "dimensionless", "": "dimensionless"}
#: Where no unit is known.
UNKNOWN = "(unit unknown)"


def default_signals(columns):
    """The columns drawn when none are chosen: the plant's link and motor angles, the controller's commands.

    Parameters
    ----------
    columns : iterable of str
        The columns of the result.

    Returns
    -------
    list of str
        Those of :data:`plots.POSITIONS` and :data:`plots.CONTROL` that the result has.
    """
    columns = set(columns)
    return [c for c in plots.POSITIONS + plots.CONTROL if c in columns]


def axis_label(unit):
    """The label of an axis of values in ``unit``: ``"angle [rad]"``; None gives :data:`UNKNOWN`.

    Parameters
    ----------
    unit : str or None

    Returns
    -------
    str
    """
    if unit is None:
        return UNKNOWN
    quantity = QUANTITIES.get(unit)
    if quantity == "dimensionless":
        return "dimensionless [1]"
    return f"{quantity} [{unit}]" if quantity else f"value [{unit}]"


def read_units(csv_path):
    """The unit of each column of a flexcosim result: its ``<name>.units.json``, else its JSON's ``units``.

    Parameters
    ----------
    csv_path : path-like
        The result's table, ``<name>.csv`` or ``<name>.parquet``.

    Returns
    -------
    dict
        Column -> unit string.

    Raises
    ------
    FlexcosimError
        The table is missing, or is no flexcosim result (neither sidecar nor JSON beside it, or unreadable).
    """
    csv_path = Path(csv_path)
    if not csv_path.is_file():
        raise FlexcosimError(f"{csv_path}: no such file")
    sidecar, meta = csv_path.with_suffix(".units.json"), csv_path.with_suffix(".json")
    if not meta.is_file():
        raise FlexcosimError(f"{csv_path}: not a flexcosim result ({meta.name} is missing beside it; "
                             f"flexcosim run writes <name>.csv or <name>.parquet with <name>.json and "
                             f"<name>.units.json)")
    try:
        if sidecar.is_file():
            units = json.loads(sidecar.read_text())
        else:
            units = json.loads(meta.read_text()).get("units", {})
    except (OSError, ValueError, AttributeError) as error:
        raise FlexcosimError(f"{csv_path}: not a flexcosim result ({error})") from None
    if not isinstance(units, dict):
        raise FlexcosimError(f"{csv_path}: not a flexcosim result (its units are no column -> unit mapping)")
    return {str(k): str(v) for k, v in units.items()}


def _choose(columns, signals, csv_path):
    """The columns to draw, each checked; an unknown one is refused, with the close matches."""
    if not signals:
        chosen = default_signals(columns)
        if not chosen:
            raise FlexcosimError(f"{csv_path}: none of the default signals ({', '.join(plots.POSITIONS)}, "
                                 f"{', '.join(plots.CONTROL)}) is in the table; choose with --signals from: "
                                 f"{', '.join(c for c in columns if c != 'time')}")
        return chosen
    problems = []
    for signal in signals:
        if signal not in columns:
            close = difflib.get_close_matches(signal, columns, n=3, cutoff=0.5)
            problems.append(f"unknown signal {signal!r}" + (f" (close matches: {', '.join(close)})" if close
                                                             else " (no close match)"))
    if problems:
        raise FlexcosimError(f"{csv_path}: " + "; ".join(problems) + f"; the columns: "
                             f"{', '.join(c for c in columns if c != 'time')}")
    return list(dict.fromkeys(signals))


def plot(csv_path, signals=None, out=None, figure_format="png"):
    """Plot columns of a result against time, one panel per unit, and write the figure.

    Parameters
    ----------
    csv_path : path-like
        A ``<name>.csv`` or ``<name>.parquet`` written by :func:`orchestrator.cosim.results.write`.
    signals : list of str, optional
        The columns to draw; default :func:`default_signals`.
    out : path-like, optional
        The figure file; default ``<name>_plot.<figure_format>`` beside the table.
    figure_format : {"png", "svg", "pdf"}

    Returns
    -------
    pathlib.Path
        The figure written.

    Raises
    ------
    FlexcosimError
        A missing file, a table that is no flexcosim result (or a Parquet one without pyarrow), an unknown
        signal or format; nothing is written.
    """
    from ..cosim import results

    if figure_format not in plots.FORMATS:
        raise FlexcosimError(f"figure format {figure_format!r}: expected one of {', '.join(plots.FORMATS)}")
    csv_path = Path(csv_path)
    units = read_units(csv_path)
    try:
        res = results.read(csv_path)
    except (OSError, ValueError, KeyError) as error:
        raise FlexcosimError(f"{csv_path}: not a flexcosim result ({type(error).__name__}: {error})") from None
    table = res.table
    if "time" not in table:
        raise FlexcosimError(f"{csv_path}: not a flexcosim result (no time column)")
    chosen = _choose(list(table.columns), signals, csv_path)
    out = Path(out) if out is not None else csv_path.with_name(f"{csv_path.stem}_plot.{figure_format}")
    if not out.parent.is_dir():
        raise FlexcosimError(f"{out}: its folder {out.parent} does not exist")
    fig = _draw(res, chosen, units)
    try:
        plots.save(fig, out, figure_format)
    except OSError as error:
        raise FlexcosimError(f"cannot write {out}: {error.strerror or error}") from None
    return out


def _draw(res, chosen, units):
    """The figure: one panel per unit (in the order first chosen), a shared time axis."""
    panels = {}
    for column in chosen:
        panels.setdefault(units.get(column), []).append(column)
    fig, axes = plots.plt.subplots(len(panels), 1, figsize=(6.4, 1.2 + 2.4 * len(panels)), sharex=True,
                                   squeeze=False)
    table, q_ref = res.table, res.info.get("q_ref")
    for ax, (unit, columns) in zip(axes[:, 0], panels.items()):
        for column in columns:
            if column.startswith("controller."):  # sampled commands: held between samples
                ax.step(table["time"], table[column], where="post", lw=1.1, label=column)
            else:
                ax.plot(table["time"], table[column], lw=1.1, label=column)
        if unit == "rad" and q_ref and any(c.startswith("plant.q_") for c in columns):
            for k, value in enumerate(q_ref):
                ax.axhline(value, color="k", lw=0.6, ls=":", label="set point $q^*$" if k == 0 else None)
        ax.set_ylabel(axis_label(unit))
        ax.legend(fontsize=plots.LEGEND_PT, ncol=min(3, len(columns) + 1))
        ax.grid(alpha=0.3)
    time_unit = units.get("time")
    axes[-1, 0].set_xlabel(f"time [{time_unit}]" if time_unit else f"time {UNKNOWN}")
    title = f"{res.name}: {res.status}"
    axes[0, 0].set_title(title if len(title) < 90 else title[:87] + "...", color="C3" if res.diverged else "k")
    return fig
