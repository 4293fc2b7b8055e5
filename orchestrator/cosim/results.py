"""A run's results: the table, its status, and its files (CSV or Parquet, units, JSON) written atomically.

The JSON is strict (other tools parse it): a NaN or infinite value is written
as null, and its dotted name and value are listed under ``non_finite``.

A row at time t holds each recorded output as its component last gave it
(at its latest communication point <= t) and each recorded input as last
set on it; see :mod:`orchestrator.cosim.master`.
"""
import csv
import dataclasses
import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from . import columns
from ..errors import FlexcosimError
from ..storage import atomic_write, file_digest


@dataclasses.dataclass
class Results:
    """The table of one run and how the run ended (``table`` is None where only the metrics are kept)."""

    name: str
    table: pd.DataFrame
    diverged: bool = False
    diverged_at: float | None = None
    reason: str = ""
    wall_time: float = 0.0
    info: dict = dataclasses.field(default_factory=dict)

    @property
    def status(self):
        return f"diverged at t = {self.diverged_at:.6g} s: {self.reason}" if self.diverged else "completed"

    def meta(self):
        """Everything but the table, as JSON-ready values."""
        return dict(name=self.name, status=self.status, diverged=self.diverged, diverged_at=self.diverged_at,
                    reason=self.reason, wall_time=self.wall_time,
                    rows=None if self.table is None else len(self.table), **self.info)


def ensure_folder(folder):
    """Create an output folder, or raise a FlexcosimError that names it.

    Parameters
    ----------
    folder : path-like
        The folder; missing parents are created too, and an existing folder is fine.

    Returns
    -------
    pathlib.Path
        ``folder``, which now exists.

    Raises
    ------
    FlexcosimError
        The folder cannot be created (e.g. no permission, or a file in the way).
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise FlexcosimError(f"cannot create the output folder {folder}: {error.strerror or error}") from None
    return folder


#: The formats of a run's table, each the ending of its file: ``<name>.csv``, ``<name>.parquet``.
TABLE_FORMATS = ("csv", "parquet")

#: The files of a run ``<name>``, by their endings.
RUN_FILES = (".csv", ".parquet", ".units.json", ".json")


def run_of(path):
    """The name of the run that a file of it belongs to: ``t-001.units.json`` -> ``t-001``.

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    str
        The file name without the first of :data:`RUN_FILES` it ends with (else without its suffix).
    """
    ending = next((e for e in RUN_FILES if path.name.endswith(e)), path.suffix)
    return path.name[: len(path.name) - len(ending)] if ending else path.name


def strict_json(value, path="", non_finite=None):
    """A copy of ``value`` with every NaN and infinite float replaced by None, for strict JSON.

    Parameters
    ----------
    value : object
        JSON-ready data: dicts, lists, tuples, numbers, strings, booleans, None.
    path : str
        The dotted name of ``value`` itself.
    non_finite : dict, optional
        Filled with dotted name -> ``"nan"``, ``"inf"`` or ``"-inf"`` for every value replaced.

    Returns
    -------
    object
        The same structure, safe for ``json.dumps(..., allow_nan=False)``.
    """
    non_finite = {} if non_finite is None else non_finite
    if isinstance(value, dict):
        return {k: strict_json(v, f"{path}.{k}" if path else str(k), non_finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v, f"{path}[{i}]", non_finite) for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        non_finite[path] = repr(value)
        return None
    return value


class _HashingWriter:
    """A text or binary handle that also hashes what goes through it, so a table's digest costs no second pass."""

    def __init__(self, handle):
        self.handle, self.digest, self.size = handle, hashlib.sha256(), 0

    @property
    def closed(self):  # pyarrow asks before it writes
        return self.handle.closed

    def write(self, data):
        raw = data.encode() if isinstance(data, str) else data
        self.digest.update(raw)
        self.size += len(raw)
        return self.handle.write(data)


def _pyarrow():
    """pyarrow and its Parquet module, or a FlexcosimError that says how to install them."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise FlexcosimError("the parquet format needs pyarrow, which is not installed: pip install pyarrow "
                             "(or pip install 'flexcosim[parquet]')") from None
    return pyarrow, pyarrow.parquet


def check_format(table_format):
    """Check a table format before anything runs: a known one, whose writer is installed.

    Parameters
    ----------
    table_format : str
        One of :data:`TABLE_FORMATS`.

    Raises
    ------
    FlexcosimError
        An unknown format, or ``"parquet"`` without pyarrow installed.
    """
    if table_format not in TABLE_FORMATS:
        raise FlexcosimError(f"table format {table_format!r}: expected one of {', '.join(TABLE_FORMATS)}")
    if table_format == "parquet":
        _pyarrow()


def _write_parquet(table, handle):
    """The table as Parquet, each column of its kind's type (float64 where none is given), with its ``unit``."""
    pa, pq = _pyarrow()
    units, types = table.attrs.get("units", {}), table.attrs.get("types", {})
    fields = [pa.field(c, columns.arrow_type(pa, types.get(c, "Float64")),
                       metadata={"unit": units[c]} if c in units else None) for c in table]
    attrs = {"units": units, **({"types": types} if set(types.values()) - {"Float64"} else {})}
    # pandas.read_parquet restores DataFrame.attrs from this key
    schema = pa.schema(fields, metadata={"PANDAS_ATTRS": json.dumps(attrs)})
    pq.write_table(pa.Table.from_pandas(table, schema=schema, preserve_index=False), handle)


def _write_csv(table, handle, chunk=4096):
    """``table.to_csv(handle, index=False)``, byte for byte, about twice as fast for an all-float64 table.

    Python's ``repr`` of a float is the shortest form that reads back exactly,
    as pandas writes it; pandas writes NaN as an empty field, so a table with
    a NaN (or a column of another type) goes through pandas itself.
    """
    if not (table.dtypes == np.float64).all() or table.isna().to_numpy().any():
        table.to_csv(handle, index=False)
        return
    values = table.to_numpy()
    header = io.StringIO()
    csv.writer(header, lineterminator="\n").writerow(table.columns)  # quoted as pandas quotes names
    handle.write(header.getvalue())
    for start in range(0, len(values), chunk):
        handle.write("".join(",".join(map(repr, row)) + "\n" for row in values[start:start + chunk].tolist()))


def write(results, folder, table_format="csv"):
    """Write ``<name>.<table_format>`` (the table), ``<name>.units.json`` (column -> unit) and ``<name>.json``.

    Each file is written atomically. ``pandas.read_json("<name>.units.json",
    typ="series")`` gives the units beside a ``pandas.read_csv("<name>.csv")``;
    a Parquet table carries them too: each field's ``unit`` metadata, and
    ``pandas.read_parquet("<name>.parquet").attrs["units"]``.

    The JSON records the table's row count, size and SHA-256 under its format
    (``csv`` or ``parquet``), so that a table cut short or replaced is never
    taken for this run's (:func:`read` with ``verify``); a table of the other
    format left from before is removed. The JSON is strict: see the module notes.

    Parameters
    ----------
    results : Results
    folder : path-like
    table_format : {"csv", "parquet"}

    Returns
    -------
    pathlib.Path
        The table's file.

    Raises
    ------
    FlexcosimError
        The folder cannot be written, or the format is unknown or not installed (:func:`check_format`).
    """
    check_format(table_format)
    folder = Path(folder)
    path = folder / f"{results.name}.{table_format}"

    def write_table(handle):
        hashing = _HashingWriter(handle)
        if table_format == "parquet":
            _write_parquet(results.table, hashing)
        else:
            _write_csv(columns.for_csv(results.table), hashing)
        results.info[table_format] = dict(rows=len(results.table), bytes=hashing.size,
                                          sha256=hashing.digest.hexdigest())

    for other in TABLE_FORMATS:  # the JSON describes one table
        results.info.pop(other, None)
    units = results.table.attrs.get("units", {})
    try:
        atomic_write(path, write_table, "wb" if table_format == "parquet" else "w")
        atomic_write(folder / f"{results.name}.units.json", lambda h: json.dump(units, h, indent=1))
        write_meta(results, folder)
        for other in TABLE_FORMATS:  # a stale table beside a JSON that no longer describes it
            if other != table_format:
                (folder / f"{results.name}.{other}").unlink(missing_ok=True)
    except OSError as error:
        raise FlexcosimError(f"cannot write results to {folder}: {error.strerror or error}") from None
    return path


def write_meta(results, folder):
    """(Re)write ``<name>.json`` alone, e.g. with metrics computed after :func:`write`.

    Parameters
    ----------
    results : Results
        Written before by :func:`write` (its ``info["csv"]`` or ``info["parquet"]`` describes the table).
    folder : path-like

    Returns
    -------
    pathlib.Path
        The JSON file.

    Raises
    ------
    FlexcosimError
        The folder cannot be written.
    """
    path = Path(folder) / f"{results.name}.json"
    non_finite = {}
    meta = strict_json(results.meta(), non_finite=non_finite)
    meta["non_finite"] = non_finite
    try:
        atomic_write(path, lambda h: json.dump(meta, h, indent=2, allow_nan=False))
    except OSError as error:
        raise FlexcosimError(f"cannot write results to {folder}: {error.strerror or error}") from None
    return path


def read(path, verify=False):
    """Read a table written by :func:`write` (CSV or Parquet, by its ending) back into a :class:`Results`.

    Parameters
    ----------
    path : path-like
        ``<name>.csv`` or ``<name>.parquet``; ``<name>.json`` must be beside it.
    verify : bool
        Check first that the table is the one the JSON describes (its format, size and SHA-256).

    Returns
    -------
    Results
        ``table.attrs["units"]`` maps each column to its unit, ``table.attrs["types"]`` to its kind
        (:mod:`orchestrator.cosim.columns`); each column is of its kind's dtype.

    Raises
    ------
    OSError
        A file is missing or unreadable.
    ValueError
        The file is no ``.csv`` or ``.parquet``, the JSON or the table is not valid, or
        (``verify``) the table is not the one the JSON describes.
    KeyError
        The JSON lacks a key that :func:`write` writes (``verify``: it describes no table of this format).
    FlexcosimError
        A Parquet table, and pyarrow is not installed.
    """
    path = Path(path)
    table_format = path.suffix.removeprefix(".")
    if table_format not in TABLE_FORMATS:
        raise ValueError(f"{path}: not a result table (expected <name>.csv or <name>.parquet)")
    meta = json.loads(path.with_suffix(".json").read_text())
    if verify:
        recorded = meta[table_format]
        if path.stat().st_size != recorded["bytes"] or file_digest(path) != recorded["sha256"]:
            raise ValueError(f"{path} is not the table that {path.with_suffix('.json').name} describes")
    if table_format == "parquet":
        table = _pyarrow()[1].read_table(path).to_pandas()
    else:  # each column of its kind (float without one: plant.fault, of whole numbers, too)
        table = columns.read_csv(path, meta.get("types", {}))
    table.attrs["units"] = meta.get("units", {})
    table.attrs["types"] = meta.get("types", {})
    info = {k: v for k, v in meta.items()
            if k not in ("name", "status", "diverged", "diverged_at", "reason", "wall_time", "rows", "non_finite")}
    return Results(meta["name"], table, meta["diverged"], meta["diverged_at"], meta["reason"],
                   meta["wall_time"], info)
