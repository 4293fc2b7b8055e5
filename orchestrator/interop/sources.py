"""A scenario from any file flexcosim reads: a scenario TOML file, or an SSP 1.0 archive.

Commands take either (``flexcosim run system.ssp``); an archive is read by
:func:`orchestrator.interop.ssp_import.raw_scenario`, then overridden and
validated as a TOML file is (:func:`orchestrator.cosim.scenario.from_raw`).
"""
import zipfile
from pathlib import Path

from ..cosim import scenario as toml_scenario
from .ssp_import import raw_scenario


def is_archive(path):
    """An SSP archive rather than TOML: a ``.ssp`` name, or a zip file's content.

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    bool
    """
    return path.suffix.lower() == ".ssp" or zipfile.is_zipfile(path)


def load(path, overrides=()):
    """Read, override (``--set`` strings) and validate a scenario file or an SSP archive.

    Parameters
    ----------
    path : path-like
        The scenario TOML file, or an SSP 1.0 archive.
    overrides : iterable of str
        ``KEY=VALUE`` strings as given to ``--set``, applied in order before validation.

    Returns
    -------
    Scenario
        The validated scenario, with ``source`` set to ``path``.

    Raises
    ------
    ScenarioError
        As :func:`orchestrator.cosim.scenario.load`; an archive that cannot be read or holds
        what flexcosim cannot run (:func:`orchestrator.interop.ssp_import.raw_scenario`).
    """
    path = Path(path)
    if is_archive(path):
        return toml_scenario.from_raw(raw_scenario(path), path, overrides)
    return toml_scenario.load(path, overrides)
