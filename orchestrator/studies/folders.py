"""The folder of a sweep or a Monte Carlo study: what it was made from, and the files of another one.

``sweep.json`` records the raw scenario (``--set`` values included) that a
folder holds the runs of, and the format of their tables, so that a rerun with
other settings is refused instead of mixing two studies beside one summary.
"""
import hashlib
import json
from pathlib import Path

from ..cosim.results import ensure_folder, run_of
from ..errors import FlexcosimError
from ..storage import atomic_write, portable

MANIFEST = "sweep.json"


def _differences(old, new, prefix=""):
    """The dotted keys whose values differ between two raw scenarios."""
    keys = []
    for key in sorted(set(old) | set(new), key=str):
        dotted = f"{prefix}{key}"
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            keys += _differences(a, b, f"{dotted}.")
        elif a != b:
            keys.append(dotted)
    return keys


def _is_run(meta):
    """True if ``meta`` is the JSON of a flexcosim run."""
    try:
        data = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "spec_hash" in data


#: Files of a whole sweep or Monte Carlo study (besides its runs'), removed with its runs by ``replace``.
FOLDER_FILES = ("summary.csv", "montecarlo.csv", "montecarlo.json", "engine.json")
#: A sweep's record of the engine its runs ran on, and why (a Monte Carlo study's is in montecarlo.json).
ENGINE = "engine.json"
FOLDER_FIGURES = ("metrics", "histograms", "scatter")


def figure_file(name, figure):
    """The file name of a study's figure.

    Parameters
    ----------
    name : str
        The study's name.
    figure : str
        One of :data:`FOLDER_FIGURES`.

    Returns
    -------
    str
        ``<name>_<figure>.png``.
    """
    return f"{name}_{figure}.png"


def claim_folder(scenario, out_dir, replace=False, log=print, raw=None, table_format="csv"):
    """Make ``out_dir`` the folder of this sweep: check what it was made from, and record it.

    ``sweep.json`` records the raw scenario (``--set`` values included) that
    a sweep folder holds the runs of, and the format of their tables. A rerun
    with other settings would mix two sweeps beside one ``summary.csv``, so it
    is refused, unless ``replace`` removes the other sweep's files first.

    Parameters
    ----------
    scenario : Scenario
        The swept scenario.
    out_dir : path-like
        The sweep's folder (created if missing).
    replace : bool
        Remove the files of another sweep found there (its runs, summary and figure) instead of refusing.
    log : callable
        Told when files are replaced.
    raw : dict, optional
        What identifies the folder's runs, if not ``scenario.raw`` (a Monte Carlo study: its seed).
    table_format : {"csv", "parquet"} or None
        The format of the runs' tables, recorded as ``format``; another one is refused as other
        settings are. None: the runs keep no tables (a Monte Carlo study without them), so any format goes.

    Returns
    -------
    bool
        True if another sweep's files were removed.

    Raises
    ------
    FlexcosimError
        The folder holds another sweep, and ``replace`` is False; the message says how to go on.
    """
    out_dir = ensure_folder(out_dir)
    manifest = Path(out_dir) / MANIFEST
    raw = portable(scenario.raw) if raw is None else raw
    identity = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
    old = _read_manifest(manifest)
    before = None if old is None else old.get("format", "csv")  # a folder made before the choice holds CSV
    other_format = table_format is not None and before not in (None, table_format)
    replaced = old is not None and (old.get("identity") != identity or other_format)
    if replaced:
        if not replace:
            other = f"sweep {old['name']!r}" if old["name"] else "another sweep"
            why = _why(old, raw, identity, table_format if other_format else None)
            raise FlexcosimError(f"{out_dir} holds the runs of {other} made with other settings ({why}); run into "
                                 f"a new folder with --out NEW_DIR, or replace this one with --replace")
        name = old.get("name", "")
        log(f"{scenario.name}: replaced {_remove_sweep(out_dir, name)} files of sweep {name!r} in {out_dir}")
    recorded = before if table_format is None and not replaced else table_format  # no tables: the folder's stay
    if old is None or replaced or recorded != before:
        record = dict(name=scenario.name, identity=identity, format=recorded, source=scenario.source, raw=raw)
        atomic_write(manifest, lambda h: json.dump(record, h, indent=2, default=str))
    return replaced


def _read_manifest(manifest):
    """A folder's ``sweep.json``: None if there is none; one that matches no sweep if it is unreadable."""
    try:
        old = json.loads(manifest.read_text())
        if not (isinstance(old, dict) and isinstance(old.get("name"), str)):
            raise ValueError("not a sweep.json")
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"name": "", "identity": "unreadable"}
    return old


def _why(old, raw, identity, table_format):
    """How a folder's sweep differs from this one: its dotted keys, and ``table_format`` if that is new."""
    if not isinstance(old.get("raw"), dict):
        return "its sweep.json cannot be read"
    differ = _differences(old["raw"], raw) if old.get("identity") != identity else []
    if table_format:
        differ.append(f"format ({old.get('format', 'csv')}, now {table_format})")
    return f"they differ in {', '.join(differ)}"


def _remove_sweep(out_dir, name):
    """Remove the files of sweep ``name`` from ``out_dir`` (its runs', summary's and figures'); how many."""
    # its runs are <name>-<i> (a scenario without [sweep] runs as <name>), their files <run>.csv or .parquet,
    # .json, .units.json; without a readable name, the runs are those whose JSON flexcosim wrote (a spec_hash)
    folder_files = FOLDER_FILES + tuple(figure_file(name, figure) for figure in FOLDER_FIGURES)
    stale = [p for p in Path(out_dir).iterdir() if p.name in folder_files
             or (p.suffix in (".csv", ".parquet", ".json", ".png")
                 and ((name and (run_of(p) == name or run_of(p).startswith(f"{name}-")))
                      or (not name and _is_run(p.with_name(f"{run_of(p)}.json")))))]
    for path in stale:
        path.unlink()
    return len(stale)
