"""From a validated scenario to typed parameters: the one place where parameters are checked.

Every command that reads a scenario calls :func:`resolve` before it does
anything else, so a bad parameter is rejected the same way, with the same
message, by ``run``, ``sweep``, ``analyze``, ``export`` and ``paper``. The
defaults and the checks are those of the FMUs themselves: the parameter
dataclasses in ``fmus/`` (see :attr:`orchestrator.registry.Model.parameter_classes`).

A component whose ``fmu`` is a path to a foreign ``.fmu`` has no registered
equations; its parameters are checked against its model description when
the system is opened. The components named ``plant`` and ``controller`` are
the roles that the analysis, the references and the metrics read; each must
be a model of that kind.
"""
import dataclasses
import difflib

from fmus.controller.interface import ObserverOptions
from fmus.faults import is_number
from fmus.parameters import ParameterError

from .. import registry
from ..errors import ScenarioError

ROLES = ("plant", "controller")  # the components that experiments read, by name


@dataclasses.dataclass(frozen=True)
class ResolvedComponent:
    """One component's parameters, typed and checked.

    Attributes
    ----------
    name : str
        The component's name in the scenario.
    model : registry.Model or None
        The registered model, or None for a foreign FMU.
    values : dict
        The parameter values the scenario sets, to be set on the FMU (floats for Real parameters).
    groups : dict
        Parameter dataclass -> its instance, defaults filled in (empty for a foreign FMU).
    """

    name: str
    model: object
    values: dict
    groups: dict

    def get(self, parameter_class):
        """The instance of one parameter dataclass (KeyError if the model has none)."""
        return self.groups[parameter_class]


@dataclasses.dataclass(frozen=True)
class Resolved:
    """A scenario with the typed parameters of every component.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario.
    components : dict
        Component name -> :class:`ResolvedComponent`, in the order of the scenario.
    """

    scenario: object
    components: dict

    def component(self, name):
        """The :class:`ResolvedComponent` called ``name``."""
        return self.components[name]

    @property
    def plant(self):
        """The component ``plant``, or None."""
        return self.components.get("plant")

    @property
    def controller(self):
        """The component ``controller``, or None."""
        return self.components.get("controller")

    @property
    def controller_model(self):
        """The registered model of the component ``controller``, or None (none, or a foreign FMU)."""
        return self.controller.model if self.controller else None

    @property
    def law(self):
        """The controller's law module, or None for a foreign controller FMU."""
        model = self.controller.model if self.controller else None
        return model.equations if model else None

    @property
    def law_parameters(self):
        """The controller's ``law.Parameters`` instance, or None for a foreign controller."""
        return self.controller.groups.get(self.law.Parameters) if self.law else None

    @property
    def plant_parameters(self):
        """The plant's ``PlantParameters`` instance, or None for a foreign plant."""
        model = self.plant.model if self.plant else None
        return self.plant.groups.get(model.equations.PlantParameters) if model else None

    @property
    def observer(self):
        """The controller's ``ObserverOptions``, or None for a stateless or foreign controller."""
        return self.controller.groups.get(ObserverOptions) if self.controller else None

    @property
    def set_point(self):
        """q* = [q_ref1, q_ref2] of the controller (for a foreign one: as the scenario sets it, else None)."""
        if self.law:
            return [self.law_parameters.q_ref1, self.law_parameters.q_ref2]
        values = self.controller.values if self.controller else {}
        return [values["q_ref1"], values["q_ref2"]] if {"q_ref1", "q_ref2"} <= set(values) else None

    @property
    def saturation_bounds(self):
        """The bounds of |u_i| of a saturated controller (None if its law has none)."""
        law = self.law
        return list(law.bounds(self.law_parameters)) if law and hasattr(law, "bounds") else None


def _resolve_component(scenario, name, problems):
    component, role = scenario.component(name), name
    model = registry.model(component.fmu)
    kind = name if name in ROLES else None
    if model is None:
        if not component.fmu.endswith(".fmu"):
            problems.append(f"{scenario.source}: {name}.fmu: unknown model {component.fmu!r}; use one of "
                            f"{', '.join(registry.names(kind))} or a path to a .fmu file")
        return ResolvedComponent(name, None, dict(component.parameters), {})
    if kind and model.kind != kind:  # its parameters are not this role's: nothing more to check
        problems.append(f"{scenario.source}: {name}.fmu: {model.name} is a {model.kind} model, not a {kind};"
                        f" use one of {', '.join(registry.names(kind))}")
        return ResolvedComponent(name, model, dict(component.parameters), {})
    where = f"{scenario.source}: {role}.parameters"
    fields = {f.name: (cls, f) for cls in model.parameter_classes for f in dataclasses.fields(cls)}
    values, by_class = {}, {cls: {} for cls in model.parameter_classes}
    for name, value in component.parameters.items():
        if name not in fields:
            close = difflib.get_close_matches(name, list(fields), n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            problems.append(f"{where}.{name}: {model.name} ({role}) has no parameter {name!r}{hint}")
            continue
        cls, field = fields[name]
        if isinstance(field.default, str):
            ok, kind = isinstance(value, str), "String"
        else:
            ok, kind = is_number(value), "Real"
        if not ok:
            problems.append(f"{where}.{name}: {model.name} ({role}): {name} is {kind}, "
                            f"got {type(value).__name__} {value!r}")
            continue
        values[name] = value if kind == "String" else float(value)
        by_class[cls][name] = values[name]
    groups = {}
    for cls, given in by_class.items():
        try:
            groups[cls] = cls(**given)
        except ParameterError as error:
            named = [n for n in error.names if n in given] or list(error.names[:1]) or ["?"]
            reason = str(error).removeprefix(f"{cls.__name__}: ")
            problems.append(f"{where}.{named[0]}: {model.name} ({role}): {reason}")
        except ArithmeticError as error:  # a check's arithmetic overflowed: the values are beyond any model
            named = ", ".join(given) or "?"
            problems.append(f"{where}.{named}: {model.name} ({role}): these values are too large for the model's "
                            f"checks ({type(error).__name__}: {error})")
    for instance in groups.values():  # an angle beyond the divergence limit, given or default: it would diverge
        for field in dataclasses.fields(instance):
            name, value = field.name, getattr(instance, field.name)
            angle = field.metadata.get("robot_angle")
            if angle and not abs(value) <= scenario.divergence_limit:
                problems.append(f"{where}.{name}: {model.name} ({role}): {name} = {value!r} rad is beyond "
                                f"master.divergence_limit = {scenario.divergence_limit:g} rad: the run would "
                                f"{'start' if angle == 'initial' else 'end'} diverged (raise the limit if "
                                f"that is meant)")
    return ResolvedComponent(role, model, values, groups)


def resolve(scenario):
    """Check and type every parameter of every component of a scenario.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (:func:`orchestrator.cosim.scenario.validate`).

    Returns
    -------
    Resolved

    Raises
    ------
    ScenarioError
        Listing every unknown parameter, wrongly typed value and violated
        model condition, each naming the file, the key and the component.
    """
    problems = []
    parts = {name: _resolve_component(scenario, name, problems) for name in scenario.names}
    if problems:
        raise ScenarioError(problems)
    return Resolved(scenario, parts)


def with_own_models(resolved):
    """The scenario again, each component whose ``.fmu`` is flexcosim's build of a registered model as that model.

    For what reads the models' equations (the analysis), not for a run: an
    FMU built from the installed sources (:func:`orchestrator.fmu.bundle.own_model`),
    e.g. one of an exported SSP archive, has exactly those equations.

    Parameters
    ----------
    resolved : Resolved

    Returns
    -------
    Resolved
        ``resolved`` itself if no component changes.

    Raises
    ------
    ScenarioError
        A component's ``.fmu`` file does not exist, or the parameters the scenario gives such a
        component are refused by its model's checks.
    """
    from ..fmu.bundle import own_model
    from .scenario import validate

    scenario, raw = resolved.scenario, None
    for name in scenario.names:
        if resolved.component(name).model is None:
            path = scenario.fmu_path(name, ".")
            if not path.is_file():
                raise ScenarioError([f"{scenario.source}: {name}.fmu: FMU file not found: {path}"])
            model = own_model(path)
            if model:
                raw = raw or {key: dict(value) if isinstance(value, dict) else value for key, value in scenario.raw.items()}
                raw[name]["fmu"] = model
    return resolved if raw is None else resolve(validate(raw, scenario.source))
