"""What each FMU declares: its variables with causality, unit, start value and description."""
from ..cosim.instance import read_description, unit_of

COLUMNS = ("name", "causality", "unit", "start", "description")


def variables(fmu_path):
    """One dict per variable of an FMU, in model-description order."""
    md = read_description(fmu_path)
    return [
        dict(name=v.name, causality=v.causality, unit=unit_of(v),
             start=v.start if v.start is not None else "", description=v.description or "")
        for v in md.modelVariables
    ]


def markdown_table(rows):
    """A Markdown table of :func:`variables` rows."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        cells = [f"`{row['name']}`", row["causality"], row["unit"], str(row["start"]), row["description"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def markdown(fmu_paths):
    """One section per FMU: its model description text and its variable table."""
    parts = []
    for model, path in fmu_paths.items():
        parts.append(f"#### {model}\n\n{read_description(path).description}\n\n{markdown_table(variables(path))}\n")
    return "\n".join(parts)
