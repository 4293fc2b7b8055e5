"""What each FMU declares: its variables with causality, unit, start value and description."""
from .description import read_description, unit_of

COLUMNS = ("name", "causality", "unit", "start", "description")


def variables(fmu_path):
    """One dict per variable of an FMU, in model-description order.

    Parameters
    ----------
    fmu_path : path-like
        The ``.fmu`` file.

    Returns
    -------
    list of dict
        Keys :data:`COLUMNS`: ``name``, ``causality``, ``unit`` ('' when
        none is declared), ``start`` (the declared start value as a string,
        '' when none) and ``description`` ('' when none).

    Raises
    ------
    FmuError
        The file is missing or is no readable FMU.
    """
    md = read_description(fmu_path)
    return [
        dict(name=v.name, causality=v.causality, unit=unit_of(v),
             start=v.start if v.start is not None else "", description=v.description or "")
        for v in md.modelVariables
    ]


def markdown_table(rows):
    """A Markdown table of :func:`variables` rows.

    Parameters
    ----------
    rows : iterable of dict
        Rows with the keys of :data:`COLUMNS`, as :func:`variables` returns them.

    Returns
    -------
    str
        A header of :data:`COLUMNS` and one line per row, the name in
        backticks and any ``|`` in a cell escaped; no trailing newline.
    """
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        cells = [f"`{row['name']}`", row["causality"], row["unit"], str(row["start"]), row["description"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def markdown(fmu_paths):
    """One section per FMU: its model description text and its variable table.

    Parameters
    ----------
    fmu_paths : dict
        Model name -> ``.fmu`` path, as :func:`orchestrator.fmu.build.build_all`
        returns it.

    Returns
    -------
    str
        Per FMU, in the order of ``fmu_paths``: a ``#### <model>`` heading,
        the ``description`` of its model description and its
        :func:`markdown_table`.

    Raises
    ------
    FmuError
        A file is missing or is no readable FMU.
    """
    parts = []
    for model, path in fmu_paths.items():
        parts.append(f"#### {model}\n\n{read_description(path).description}\n\n{markdown_table(variables(path))}\n")
    return "\n".join(parts)
