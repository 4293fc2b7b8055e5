"""An FMU file on its way to an instance: what it must have to be loaded, and its unpacked folder.

Each :class:`~orchestrator.cosim.instance.FmuInstance` unpacks its FMU into a folder of its own,
named after the process, so that the folders of a process that was killed can be found and removed.
"""
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from fmpy import extract as fmpy_extract

from ..fmu.description import FmuError
from ..storage import pid_alive


def check_pythonfmu_files(path, description):
    """Raise FmuError if a pythonfmu FMU lacks the entry script its C layer loads: without it the host crashes.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    description : fmpy.model_description.ModelDescription
        Its model description (an FMU of another generation tool is not looked into).

    Raises
    ------
    FmuError
        The archive cannot be read, or ``resources/slavemodule.txt`` or the script it names is missing.
    """
    if not (description.generationTool or "").startswith("PythonFMU"):
        return
    pointer = "resources/slavemodule.txt"
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            module = archive.read(pointer).decode(errors="replace").strip() if pointer in names else None
    except zipfile.BadZipFile as error:
        raise FmuError(f"{path} cannot be unpacked: {error}") from None
    needed = pointer if module is None else f"resources/{module}.py"
    if needed not in names:
        raise FmuError(f"{path} is a {description.generationTool} FMU without {needed}, so it cannot run; "
                       f"rebuild it")


def check_supported(path, description):
    """Raise FmuError naming what an FMU needs that the master does not run: clocks, array inputs or outputs.

    Event mode, early return and intermediate updates are no reason: an FMI 3.0 FMU that offers
    them runs without them (the master instantiates it so), as the standard lets every one.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file, named in the message.
    description : fmpy.model_description.ModelDescription

    Raises
    ------
    FmuError
        It declares a Clock, a clocked variable, or an input or output with dimensions (an array).
    """
    variables = description.modelVariables
    clocks = [v.name for v in variables if v.type == "Clock" or v.clocks]
    arrays = [v.name for v in variables if v.dimensions and v.causality in ("input", "output")]
    problems = ([f"clocks (its clocks and clocked variables: {', '.join(clocks)})"] if clocks else []) + (
        [f"array inputs and outputs ({', '.join(arrays)})"] if arrays else [])
    if problems:
        raise FmuError(f"{path} needs {' and '.join(problems)}, which flexcosim's master does not support")


_UNPACKED = "flexcosim-fmu-"  # + "<pid>-<model>-<random>": the folders that FmuInstance unpacks into


def remove_dead_unpacked():
    """Remove the unpacked FMU folders of flexcosim processes that were killed before they could.

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    removed = []
    for folder in Path(tempfile.gettempdir()).glob(f"{_UNPACKED}*"):
        pid = folder.name[len(_UNPACKED):].partition("-")[0]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def extract(path):
    """Unpack an FMU into a new temporary folder, removed again if unpacking fails.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.

    Returns
    -------
    str
        The folder, ``flexcosim-fmu-<pid>-<model>-<random>`` in the temporary directory.

    Raises
    ------
    FmuError
        The archive cannot be unpacked.
    """
    folder = tempfile.mkdtemp(prefix=f"{_UNPACKED}{os.getpid()}-{Path(path).stem}-")
    try:
        return fmpy_extract(str(path), folder)
    except Exception as error:  # zipfile.BadZipFile (a bad CRC), zlib.error, OSError, fmpy's bare Exceptions
        shutil.rmtree(folder, ignore_errors=True)
        raise FmuError(f"{path} cannot be unpacked: {error}") from None
