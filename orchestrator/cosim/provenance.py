"""What a run's JSON says about where its numbers came from: versions, FMUs, parameters, scenario."""
import importlib.metadata
import platform

from ..storage import file_digest

_PACKAGES = ("flexcosim", "fmpy", "pythonfmu", "pythonfmu3", "numpy", "pandas", "scipy")


def versions():
    """The versions of Python and of the packages a run depends on (None for one not installed).

    Returns
    -------
    dict
    """
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _parameters(instance, given):
    """Every parameter of an FMU as it ran: its start value, or the value the scenario set."""
    out = {}
    for name, variable in instance.variables.items():
        if variable.causality == "parameter":
            out[name] = given.get(name, _start(variable))
    return out


def _start(variable):
    if variable.start is None:
        return None
    if variable.type in ("Real", "Float64"):
        return float(variable.start)
    if variable.type in ("Integer", "Int32"):
        return int(variable.start)
    if variable.type == "Boolean":
        return variable.start in (True, "true", "1")
    return variable.start


def describe(resolved, system):
    """The provenance of a run of ``resolved`` on the opened ``system``.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved.
    system : System
        Its instances (their model descriptions and files are read; no FMI call is made).

    Returns
    -------
    dict
        ``versions`` (:func:`versions`); ``fmus``: per component its file name, the absolute
        path it was loaded from, SHA-256, model name, FMI version and GUID; ``parameters``: per component every parameter value it ran
        with; ``resolved_scenario``: the scenario as validated, overrides included.
    """
    fmus, parameters = {}, {}
    for name, inst in system.instances.items():
        description = inst.description
        fmus[name] = dict(file=inst.path.name, path=str(inst.path.resolve()), sha256=file_digest(inst.path),
                          model=description.modelName,
                          fmi_version=description.fmiVersion, guid=description.guid)
        parameters[name] = _parameters(inst, resolved.component(name).values)
    return dict(versions=versions(), fmus=fmus, parameters=parameters, resolved_scenario=resolved.scenario.raw)
