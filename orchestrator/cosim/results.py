"""A run's results: the table, its status, and CSV files written atomically.

A row at time t holds the plant outputs at t and the controller outputs in
force from t on: the connected commands (``controller.i_m1``, ...) are the
values *applied* to the plant over [t, t + h_p) (after any delay or Jacobi
lag), and the other controller outputs (states, H_c) are those read at the
latest controller sample t_k <= t.
"""
import dataclasses
import json
import os
import tempfile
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


def _atomic_write(path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "w", newline="") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write(results, folder):
    """Write ``<name>.csv`` (the table, full precision) and ``<name>.json`` (status), atomically.

    The JSON is written last, so its presence marks a complete run.
    """
    folder = Path(folder)
    csv = folder / f"{results.name}.csv"
    try:
        _atomic_write(csv, lambda h: results.table.to_csv(h, index=False, float_format="%.17g"))
        _atomic_write(folder / f"{results.name}.json", lambda h: json.dump(results.meta(), h, indent=2))
    except OSError as error:
        raise FlexcosimError(f"cannot write results to {folder}: {error.strerror or error}") from None
    return csv


def read(csv_path):
    """Read a CSV written by :func:`write` back into a :class:`Results`."""
    csv_path = Path(csv_path)
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    table = pd.read_csv(csv_path, dtype=float)  # every column is float; one of whole numbers (plant.fault) too
    info = {k: v for k, v in meta.items()
            if k not in ("name", "status", "diverged", "diverged_at", "reason", "wall_time", "rows")}
    return Results(meta["name"], table, meta["diverged"], meta["diverged_at"], meta["reason"],
                   meta["wall_time"], info)
