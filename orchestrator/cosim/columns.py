"""Typed columns of a run's table: variables of any FMI type, in memory, in CSV and in Parquet.

A table whose columns are all Float64 (Real) is one float array, as it always was.
Any other kind gets a column of its own dtype (:attr:`orchestrator.fmu.types.Kind.dtype`):
float32, an integer of its width, bool, or objects (str, bytes). Each column's kind is
kept in ``table.attrs["types"]`` and in the run's JSON (``types``), so that a CSV reads
back as it was written; in a CSV a Binary value is written as hexadecimal digits.
"""
import numpy as np
import pandas as pd

from ..fmu.types import FLOAT64, KINDS


def all_float64(kinds):
    """Whether every kind is Float64: the table is then one float array.

    Parameters
    ----------
    kinds : list of Kind

    Returns
    -------
    bool
    """
    return all(k is FLOAT64 for k in kinds)


class TypedRows:
    """The rows of a table with columns of other kinds than Float64, allocated up front.

    Parameters
    ----------
    n_rows : int
        How many rows there may be.
    kinds : list of Kind
        Each column's kind but the time's.
    """

    def __init__(self, n_rows, kinds):
        self.kinds = kinds
        self.time = np.full(n_rows, np.nan)
        self.columns = [np.full(n_rows, np.nan, dtype=k.dtype) if k.is_float else np.zeros(n_rows, dtype=k.dtype)
                        for k in kinds]

    def add(self, i, t, values):
        """Row ``i``: time ``t`` and one value per column (a converted input's own, cast to the column)."""
        self.time[i] = t
        for column, value in zip(self.columns, values):
            column[i] = value

    def frame(self, n_rows, names):
        """The first ``n_rows`` rows as a DataFrame: ``time``, then ``names``, each of its kind's dtype."""
        data = {"time": self.time[:n_rows]}
        data.update((name, column[:n_rows]) for name, column in zip(names, self.columns))
        return pd.DataFrame(data)


def types_of(columns, kinds):
    """Column -> kind name, ``time`` first, for ``table.attrs["types"]`` and the run's JSON.

    Parameters
    ----------
    columns : list of str
        The recorded columns but ``time``.
    kinds : list of Kind
        Their kinds.

    Returns
    -------
    dict
    """
    return {"time": FLOAT64.name, **{c: k.name for c, k in zip(columns, kinds)}}


def _binary(table):
    types = table.attrs.get("types", {})
    return [c for c in table if types.get(c) == "Binary"]


def for_csv(table):
    """The table as a CSV writes it: each Binary value as its hexadecimal digits (a copy, where there is one).

    Parameters
    ----------
    table : pandas.DataFrame

    Returns
    -------
    pandas.DataFrame
    """
    binary = _binary(table)
    if not binary:
        return table
    out = table.copy()
    for c in binary:
        out[c] = [v.hex() for v in table[c]]
    return out


def read_csv(path, types):
    """A CSV that :func:`orchestrator.cosim.results.write` wrote, each column of its kind.

    Parameters
    ----------
    path : path-like
    types : dict
        Column -> kind name, from the run's JSON; a column it does not name is Float64 (so is
        every column of a run written before columns had types).

    Returns
    -------
    pandas.DataFrame
    """
    header = pd.read_csv(path, nrows=0).columns
    kinds = {c: KINDS[types.get(c, FLOAT64.name)] for c in header}
    if all_float64(kinds.values()):
        return pd.read_csv(path, dtype=float)
    text = [c for c, k in kinds.items() if k.dtype == "object"]
    table = pd.read_csv(path, dtype={c: (str if c in text else k.dtype) for c, k in kinds.items()},
                        keep_default_na=False, na_values={c: [""] for c, k in kinds.items() if k.is_float})
    for c in text:
        if kinds[c].name == "Binary":
            table[c] = [bytes.fromhex(v) for v in table[c]]
    return table


def arrow_type(pa, kind):
    """The pyarrow type of a kind's Parquet column.

    Parameters
    ----------
    pa : module
        pyarrow.
    kind : str
        A kind's name.

    Returns
    -------
    pyarrow.DataType
    """
    if kind in ("String", "Binary"):
        return pa.string() if kind == "String" else pa.binary()
    return pa.from_numpy_dtype(np.dtype(KINDS[kind].dtype))
