"""What the batch engine runs, and why it refuses a run: before anything runs, in words that name it.

The batch engine runs systems of flexcosim's own models: one ``FlexJointPlant``,
one controller (``SatPbc``, ``SatIntPbc`` or ``PiPbc``) and at most one
``Encoder``, under any connections, steps, algorithm, delays, timing and
record the master takes. A component given as an ``.fmu`` file runs only if
the file is a build of the installed sources (:func:`orchestrator.fmu.bundle.own_model`);
anything else is refused, never run otherwise.
"""
from .records import LAWS

#: The models of each kind the batch engine runs.
PLANTS, SENSORS = ("FlexJointPlant",), ("Encoder",)


def refusal(resolved):
    """Why the batch engine does not run a resolved scenario, or '' if it does.

    Parameters
    ----------
    resolved : Resolved
        With own-model ``.fmu`` files taken as their models (:func:`orchestrator.cosim.resolve.with_own_models`).

    Returns
    -------
    str
        One sentence naming the component and what it lacks; '' where it runs.
    """
    scenario, kinds = resolved.scenario, {"plant": [], "controller": [], "sensor": []}
    for name in scenario.names:
        component = resolved.component(name)
        fmu = scenario.component(name).fmu
        if component.model is None:
            return (f"component {name!r} is the FMU file {fmu}, which is not a build of the installed flexcosim "
                    f"sources: the batch engine runs flexcosim's own models only")
        kinds[component.model.kind].append((name, component.model.name))
    for kind, known, most in (("plant", PLANTS, 1), ("controller", tuple(LAWS), 1), ("sensor", SENSORS, 1)):
        for name, model in kinds[kind]:
            if model not in known:
                return f"component {name!r} is the model {model}, which the batch engine does not run"
        if len(kinds[kind]) > most:
            return (f"the components {', '.join(repr(n) for n, _ in kinds[kind])} are all of the kind {kind}: the "
                    f"batch engine runs at most one")
    for kind in ("plant", "controller"):
        if not kinds[kind]:
            return f"the system has no {kind}: the batch engine runs a plant and its controller"
    return ""
