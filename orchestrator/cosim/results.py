"""A run's results: the table, its status, and CSV and JSON files written atomically.

The JSON is strict (other tools parse it): a NaN or infinite value is written
as null, and its dotted name and value are listed under ``non_finite``.

A row at time t holds the plant outputs at t and the controller outputs in
force from t on: the connected commands (``controller.i_m1``, ...) are the
values *applied* to the plant over [t, t + h_p) (after any delay or Jacobi
lag), and the other controller outputs (states, H_c) are those read at the
latest controller sample t_k <= t.
"""
import dataclasses
import json
import math
import os
import secrets
from pathlib import Path

import pandas as pd

from ..errors import FlexcosimError


@dataclasses.dataclass
class Results:
    """The table of one run and how the run ended."""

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
                    reason=self.reason, wall_time=self.wall_time, rows=len(self.table), **self.info)


def ensure_folder(folder):
    """Create an output folder, or raise a FlexcosimError that names it."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise FlexcosimError(f"cannot create the output folder {folder}: {error.strerror or error}") from None
    return folder


def _atomic_write(path, write, mode="w"):
    """Write ``path`` through ``write(handle)`` into a temporary file beside it, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.part"
    # created 0666 less the umask, as open() creates the figures (mkstemp would make it 0600)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, mode, newline=None if "b" in mode else "") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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


def write(results, folder):
    """Write ``<name>.csv`` (the table, full precision) and ``<name>.json`` (status), atomically.

    The JSON is written last, so its presence marks a complete run. It is strict JSON: see the module notes.
    """
    folder = Path(folder)
    csv = folder / f"{results.name}.csv"
    try:
        _atomic_write(csv, lambda h: results.table.to_csv(h, index=False, float_format="%.17g"))
        non_finite = {}
        meta = strict_json(results.meta(), non_finite=non_finite)
        meta["non_finite"] = non_finite
        _atomic_write(folder / f"{results.name}.json", lambda h: json.dump(meta, h, indent=2, allow_nan=False))
    except OSError as error:
        raise FlexcosimError(f"cannot write results to {folder}: {error.strerror or error}") from None
    return csv


def read(csv_path):
    """Read a CSV written by :func:`write` back into a :class:`Results`."""
    csv_path = Path(csv_path)
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    table = pd.read_csv(csv_path, dtype=float)  # every column is float; one of whole numbers (plant.fault) too
    table.attrs["units"] = meta.get("units", {})
    info = {k: v for k, v in meta.items()
            if k not in ("name", "status", "diverged", "diverged_at", "reason", "wall_time", "rows", "non_finite")}
    return Results(meta["name"], table, meta["diverged"], meta["diverged_at"], meta["reason"],
                   meta["wall_time"], info)
