"""What an FMU file declares: its model description read with a clear error, and its variables' units."""
from pathlib import Path

from fmpy import read_model_description

from ..errors import FlexcosimError


class FmuError(FlexcosimError):
    """An FMU file, variable or call failed; the message names which."""


def read_description(path):
    """The model description of an FMU file, with a clear error for a bad path or file.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.

    Returns
    -------
    fmpy.model_description.ModelDescription
        The parsed ``modelDescription.xml`` (not validated against the schema).

    Raises
    ------
    FmuError
        ``path`` is not a file, or it is not a readable FMU (not a zip archive,
        no or malformed ``modelDescription.xml``).
    """
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file not found: {path}")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as error:  # fmpy raises bare Exceptions for malformed archives
        raise FmuError(f"{path} is not a readable FMU: {error}") from None


def unit_of(variable):
    """The unit an FMU declares for a model variable (its own, or its declared type's), '' if none.

    Parameters
    ----------
    variable : fmpy.model_description.ModelVariable
        A variable of a model description.

    Returns
    -------
    str
        The variable's own unit, else its declared type's unit, else ``''``.
    """
    return variable.unit or (variable.declaredType.unit if variable.declaredType else None) or ""
