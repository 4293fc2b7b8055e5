"""Run specifications: one run in plain values, and what tells a finished run from one to do.

A :class:`RunSpec` holds everything a worker anywhere needs for one run, in
plain values; :class:`Planner` makes them and tells a finished run (its files
carry the run's key) from one to do. :mod:`orchestrator.execution.execute`
runs them. Sweeps (:mod:`orchestrator.studies.sweeps`) and Monte Carlo studies
(:mod:`orchestrator.studies.montecarlo`) share all of this.
"""
import dataclasses
import json
from pathlib import Path

from ..cosim import metrics
from ..cosim.results import read
from ..cosim.runs import fmu_digests, spec_hash
from ..storage import file_digest


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep, in plain values that a worker anywhere can use.

    Attributes
    ----------
    name : str
        The run's name, ``<sweep name>-<index>``: the stem of its files.
    values : dict
        Swept key -> this run's value.
    raw : dict
        The run's raw scenario (the sweep applied).
    source : str
        Its source for messages, ``<file> [sweep run i]``.
    out_dir, fmu_dir : str
        Absolute paths of the output folder (the client writes there) and of the FMU folder
        (a worker uses its FMUs when they carry ``digests``, and builds its own otherwise).
    key : str
        :func:`orchestrator.cosim.runs.spec_hash` of the run.
    digests : tuple of str
        Each component's FMU digest that ``key`` was made with, in the scenario's order.
    shipped : tuple of tuple
        ``(component, sha256, path on the client)`` of each foreign ``.fmu``: its bytes go with the run.
    table : bool
        Keep the run's table; False keeps its JSON (status, metrics) only.
    table_format : str
        The table's format: ``"csv"`` (``<name>.csv``) or ``"parquet"`` (``<name>.parquet``).
    """

    name: str
    values: dict
    raw: dict
    source: str
    out_dir: str
    fmu_dir: str
    key: str
    digests: tuple = ()
    shipped: tuple = ()
    table: bool = True
    table_format: str = "csv"


class Planner:
    """Makes the :class:`RunSpec` of resolved runs, hashing each set of FMUs once.

    Parameters
    ----------
    out_dir, fmu_dir : path-like
        The output folder and the FMU folder (made absolute).
    table : bool
        The specs' ``table``.
    table_format : str
        The specs' ``table_format``.
    """

    def __init__(self, out_dir, fmu_dir, table=True, table_format="csv"):
        self.out_dir, self.fmu_dir = Path(out_dir).absolute(), Path(fmu_dir).absolute()
        self.table, self.table_format, self._digests, self._shas = table, table_format, {}, {}

    def spec(self, point, values):
        """The spec of one run.

        Parameters
        ----------
        point : Scenario
            The run's validated scenario (its name names the run's files).
        values : dict
            What this run varies: dotted key -> value.

        Returns
        -------
        RunSpec

        Raises
        ------
        BuildError
            The FMU sources are incomplete or the FMI runtime is missing.
        """
        fmus = tuple(point.fmu_path(name, self.fmu_dir) for name in point.names)
        if fmus not in self._digests:  # hashing the sources takes ~10 ms: once per set of FMUs
            self._digests[fmus] = fmu_digests(point, self.fmu_dir)
        digests = self._digests[fmus]
        shipped = tuple((name, self._sha(path), str(path)) for name, path in zip(point.names, fmus)
                        if point.component(name).fmu.endswith(".fmu"))
        return RunSpec(point.name, values, point.raw, point.source, str(self.out_dir), str(self.fmu_dir),
                       spec_hash(point, self.fmu_dir, digests), digests, shipped, self.table, self.table_format)

    def _sha(self, path):
        if path not in self._shas:  # a missing file is reported when the sweep checks its FMUs
            self._shas[path] = file_digest(path) if Path(path).is_file() else ""
        return self._shas[path]

    def finished(self, resolved, spec):
        """``(status, metrics)`` of a run whose files carry its key, else None.

        Parameters
        ----------
        resolved : Resolved
            The run's resolved scenario.
        spec : RunSpec
            Its spec (:meth:`spec`).

        Returns
        -------
        tuple or None
            With a table, the table of the spec's format must be the one the JSON describes,
            and the metrics are recomputed from it; without, they are read from the JSON.
        """
        return _finished(resolved, self.out_dir, spec.key, spec.table, spec.table_format)


def _finished(resolved, out_dir, key, table=True, table_format="csv"):
    """``(status, metrics)`` of the run's files if they carry ``key``, metrics recomputed; else None."""
    meta = Path(out_dir) / f"{resolved.scenario.name}.json"
    try:
        data = json.loads(meta.read_text())
        if data.get("spec_hash") != key:
            return None
        if not table and not data["postprocess_failures"]:  # the metrics as written, non-finite ones restored
            found = dict(data["metrics"])
            found.update((k.removeprefix("metrics."), float(v)) for k, v in data["non_finite"].items()
                         if k.startswith("metrics."))
            return data["status"], found
        res = read(meta.with_suffix(f".{table_format}"), verify=True)  # one cut short or replaced is not finished
        return res.status, metrics.compute(res, res.info["q_ref"], resolved.controller_model)
    except (OSError, ValueError, KeyError, AttributeError, TypeError):  # anything else than our own files
        return None
