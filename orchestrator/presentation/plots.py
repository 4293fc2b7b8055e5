"""Figures: a run's positions and control signals (as the paper's figures), sweep metrics, Monte Carlo.

PNG by default (150 dpi); SVG and PDF keep the text as text (editable, searchable), for publication.
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

matplotlib.rcParams.update({"svg.fonttype": "none", "pdf.fonttype": 42, "ps.fonttype": 42,
                            "legend.fontsize": 8, "svg.hashsalt": "flexcosim"})

from fmus.signals import ANGLES, COMMANDS  # noqa: E402

#: The figure formats :func:`save` writes.
FORMATS = ("png", "svg", "pdf")
#: Dots per inch of a PNG.
DPI = 150
#: The smallest legend font [pt].
LEGEND_PT = 8

#: The columns each run figure draws.
POSITIONS = tuple(f"plant.{s.name}" for s in ANGLES)
CONTROL = tuple(f"controller.{s.name}" for s in COMMANDS)


def _tex(name):
    """``q_l1`` -> ``$q_{l_1}$``, ``i_m2`` -> ``$i_{m_2}$``."""
    symbol, _, index = name.partition("_")
    return f"${symbol}_{{{index[:-1]}_{index[-1]}}}$"


def save(fig, path, figure_format=None, margins=None):
    """Write ``fig`` to ``path`` atomically and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
    figure_format : str, optional
        One of :data:`FORMATS`; default: the suffix of ``path``, else png.
    margins : dict, optional
        ``subplots_adjust`` arguments of a figure whose layout is known (a run's), which
        saves the extra drawing that ``tight_layout`` takes; default: ``tight_layout``.

    Returns
    -------
    path-like
        ``path``.
    """
    from pathlib import Path

    from ..storage import atomic_write

    figure_format = figure_format or Path(path).suffix.lstrip(".").lower() or "png"
    if figure_format not in FORMATS:
        figure_format = "png"
    metadata = {"Date": None} if figure_format in ("svg", "pdf") else {}  # the same figure, the same bytes
    try:
        if margins:
            fig.subplots_adjust(**margins)
        else:
            fig.tight_layout()
        atomic_write(path, lambda handle: fig.savefig(handle, dpi=DPI, format=figure_format, metadata=metadata),
                     mode="wb")
    finally:
        plt.close(fig)
    return path


_save = save
# one axes of 6.4 x 3.6 in with a title, axis labels and tick labels of at most 6 characters, which
# _short_ticks keeps them: beyond 1e4 or below 1e-2 the axis writes its power of ten apart
_RUN_MARGINS = dict(left=0.12, right=0.98, bottom=0.13, top=0.92)


def _short_ticks(ax):
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 4))


def positions(results, path, q_ref=None):
    """Link and motor angles against time, with the set point dashed."""
    table = results.table
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for signal, column in zip(ANGLES, POSITIONS):
        ax.plot(table["time"], table[column], label=_tex(signal.name), lw=1.2,
                ls="-" if signal.name.startswith("q_l") else "--")
    for k, value in enumerate(q_ref or ()):
        ax.axhline(value, color="k", lw=0.6, ls=":", label="set point $q^*$" if k == 0 else None)
    ax.set(xlabel="time [s]", ylabel=f"angle [{ANGLES[0].unit}]", title=f"Positions: {results.name}")
    if results.diverged:
        ax.set_title(f"Positions: {results.name} (diverged at {results.diverged_at:.3g} s)", color="C3")
    ax.legend(ncol=5 if q_ref else 4, fontsize=LEGEND_PT)
    ax.grid(alpha=0.3)
    _short_ticks(ax)
    return _save(fig, path, margins=_RUN_MARGINS)


def control(results, path, bounds=None):
    """Motor current commands against time, with the saturation bounds dotted."""
    table = results.table
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i, (signal, column) in enumerate(zip(COMMANDS, CONTROL), start=1):
        ax.step(table["time"], table[column], where="post", lw=1.0,
                label=f"$u_{i}$ ({_tex(signal.name)})")
    for i, b in enumerate(bounds or (), start=1):
        colour = f"C{i - 1}"
        ax.axhline(b, color=colour, lw=0.7, ls=":", label=f"saturation bound $\\pm\\bar u_{i}$ = ±{b:.3g} "
                   f"{COMMANDS[0].unit}")
        ax.axhline(-b, color=colour, lw=0.7, ls=":")
    ax.set(xlabel="time [s]", ylabel=f"current [{COMMANDS[0].unit}]", title=f"Control signals: {results.name}")
    ax.legend(fontsize=LEGEND_PT)
    ax.grid(alpha=0.3)
    _short_ticks(ax)
    return _save(fig, path, margins=_RUN_MARGINS)


def sweep_metrics(summary, x, metrics, path, group=None, units=None):
    """Each metric against the swept value ``x`` (log axis), one line per value of ``group``.

    With two or more group keys, the colour follows the first and the line style the second
    (the hardware study: colour per controller, style per encoder resolution). ``units`` maps
    ``x`` and the metrics to their units, written on the axes.
    """
    units = units or {}

    def with_unit(name):
        return f"{name} [{units[name]}]" if units.get(name) else name

    fig, axes = plt.subplots(len(metrics), 1, figsize=(6.4, 2.2 * len(metrics)), sharex=True, squeeze=False)
    group = list(group or [])
    groups = summary.groupby(group) if group else [("", summary)]
    colours, styles = {}, {}
    for ax, metric in zip(axes[:, 0], metrics):
        for label, part in groups:
            key = label if isinstance(label, tuple) else (label,)
            colour = colours.setdefault(key[0], f"C{len(colours) % 10}")
            style = styles.setdefault(key[1], ("-", "--", ":", "-.")[len(styles) % 4]) if len(key) > 1 else "-"
            part = part.sort_values(x)
            ax.plot(part[x], part[metric], "o", ls=style, color=colour, ms=3,
                    label=", ".join(map(str, key)) if label != "" else "")
        ax.set_ylabel(with_unit(metric), fontsize=8)
        ax.set_xscale("log")
        values = summary[metric].abs()
        if values.max() > 1e3 * max(values[values > 0].min(), 1e-12):  # blow-ups would flatten the rest
            ax.set_yscale("symlog", linthresh=1e-3)
        ax.grid(alpha=0.3)
    if group:
        axes[0, 0].legend(fontsize=LEGEND_PT, ncol=2)
    axes[-1, 0].set_xlabel(with_unit(x))
    return _save(fig, path)


def hardware_study(summary, path):
    """Chatter and final link error against the controller step, per controller (colour) and resolution (style)."""
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    chatter = summary["chatter_i_m1"] + summary["chatter_i_m2"]
    error = (summary["final_error_l1"] ** 2 + summary["final_error_l2"] ** 2) ** 0.5
    laws, resolutions = list(dict.fromkeys(summary["law"])), list(dict.fromkeys(summary["resolution"]))
    for k, law in enumerate(laws):
        for m, resolution in enumerate(resolutions):
            rows = (summary["law"] == law) & (summary["resolution"] == resolution)
            order = summary.loc[rows, "controller.step"].sort_values().index
            style = dict(color=f"C{k}", ls=("-", "--", ":", "-.")[m % 4], marker="o", ms=3)
            axes[0].plot(summary.loc[order, "controller.step"], chatter[order], label=f"{law}, {resolution}", **style)
            axes[1].plot(summary.loc[order, "controller.step"], error[order], **style)
    axes[0].set(yscale="log", ylabel="chatter of i_m [A/s]", title="Hardware model: friction 0.12 N m, encoders")
    axes[1].set(xscale="log", xlabel="controller step [s]", ylabel="|q_l(T) - q*| [rad]")
    axes[0].legend(fontsize=LEGEND_PT, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _finite(values):
    import numpy as np

    values = np.asarray(values, dtype=float)
    return values[np.isfinite(values)]


def histograms(table, metrics, path):
    """A histogram of each metric over the rows of ``table`` (its finite values; the count in the title)."""
    columns = min(4, len(metrics))
    rows = -(-len(metrics) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.6 * rows), squeeze=False)
    for ax, metric in zip(axes.flat, metrics):
        values = _finite(table[metric]) if metric in table else []
        if len(values):
            ax.hist(values, bins=min(30, max(5, len(values) // 3)), color="C0", alpha=0.8)
        ax.set_title(f"{metric} (n = {len(values)})", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    return _save(fig, path)


def scatter_grid(table, keys, metrics, path):
    """Each metric (rows) against each sampled key (columns); converging runs blue, the others red."""
    import numpy as np
    import pandas as pd

    fig, axes = plt.subplots(len(metrics), len(keys), figsize=(2.0 * len(keys) + 0.6, 1.7 * len(metrics) + 0.4),
                             squeeze=False, sharex="col", sharey="row")
    converging = table["converging"] if "converging" in table else pd.Series(False, index=table.index)
    good = (converging == True).to_numpy()  # noqa: E712 - True, not NaN
    for i, metric in enumerate(metrics):
        y = table[metric].to_numpy(dtype=float) if metric in table else np.full(len(table), np.nan)
        for j, key in enumerate(keys):
            ax, x = axes[i, j], table[key].to_numpy(dtype=float)
            ok = np.isfinite(x) & np.isfinite(y)
            # markers of a line, not a scatter: a few times faster to draw for 10,000 samples, and alike here
            ax.plot(x[ok & good], y[ok & good], "o", ms=2.2, color="C0", label="converging")
            ax.plot(x[ok & ~good], y[ok & ~good], "o", ms=2.2, color="C3", label="not converging")
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3)
            if i == len(metrics) - 1:
                ax.set_xlabel(key.rsplit(".", 1)[-1], fontsize=7)
            if j == 0:
                ax.set_ylabel(metric, fontsize=7)
    axes[0, 0].legend(fontsize=LEGEND_PT)
    return _save(fig, path)
