"""Declaring and validating the parameters of an equation module (stdlib only).

Each model's parameters are one frozen dataclass. A field carries its default,
unit and description, so the FMU glue, the orchestrator and the README all
read the same declaration.
"""
import dataclasses
import math


class ParameterError(ValueError):
    """A parameter value violates the model's assumptions.

    ``names`` holds the parameters concerned, so that a caller can point at the
    key that set them.
    """

    def __init__(self, message, names=()):
        super().__init__(message)
        self.names = tuple(names)

    def __reduce__(self):  # survives the trip back from a worker process
        return type(self), (str(self), self.names)


def param(default, unit, description, robot_angle=None, minimum=None):
    """Declare a Real parameter field with its unit and description.

    ``robot_angle`` marks an angle of the robot itself, ``"initial"`` or ``"set point"``: the master's
    ``divergence_limit`` bounds it. ``minimum`` is the lower bound the FMU declares (``min``): give it
    (0) exactly where ``__post_init__`` checks the field with :func:`require` (> 0 or >= 0) or
    :func:`require_whole`. FMI's ``min`` is inclusive, so for a strict > 0 it is the bound, and the
    check still refuses 0 itself.
    """
    return dataclasses.field(default=default, metadata={"unit": unit, "description": description,
                                                        "robot_angle": robot_angle, "minimum": minimum})


def choice(default, choices, description):
    """Declare a String parameter field that takes one of ``choices``."""
    return dataclasses.field(default=default, metadata={"unit": "", "description": description,
                                                        "choices": tuple(choices)})


def describe(cls):
    """Return ``[(name, default, unit, description), ...]`` for a parameter dataclass."""
    return [
        (f.name, f.default, f.metadata["unit"], f.metadata["description"])
        for f in dataclasses.fields(cls)
    ]


def pair(obj, stem):
    """Return ``(obj.<stem>1, obj.<stem>2)``: the per-joint values of a diagonal matrix."""
    return getattr(obj, stem + "1"), getattr(obj, stem + "2")


def store_pairs(obj, stems):
    """Store :func:`pair` of each stem as the attribute ``obj.<stem>``, once (in ``__post_init__``).

    The equations read ``P.<stem>`` on every evaluation of a right-hand side; a frozen dataclass
    keeps the pairs as plain attributes beside its fields (not fields: they do not enter ``==``,
    ``repr`` or the FMU's variables).
    """
    for stem in stems:
        object.__setattr__(obj, stem, pair(obj, stem))


def require(obj, names, positive=True):
    """Raise ParameterError unless every named field is finite and > 0 (or >= 0)."""
    for name in names:
        value = getattr(obj, name)
        ok = math.isfinite(value) and (value > 0.0 if positive else value >= 0.0)
        if not ok:
            bound = "> 0" if positive else ">= 0"
            raise ParameterError(f"{type(obj).__name__}: {name} = {value!r} must be finite and {bound}", (name,))


def require_finite(obj, names):
    """Raise ParameterError unless every named field is a finite number."""
    for name in names:
        if not math.isfinite(getattr(obj, name)):
            raise ParameterError(f"{type(obj).__name__}: {name} = {getattr(obj, name)!r} must be finite", (name,))


def require_whole(obj, names):
    """Raise ParameterError unless every named field is a whole number >= 0 (finite and integral-valued)."""
    for name in names:
        value = getattr(obj, name)
        if not (math.isfinite(value) and value >= 0.0 and value == math.floor(value)):
            raise ParameterError(f"{type(obj).__name__}: {name} = {value!r} must be a whole number >= 0", (name,))


def require_choices(obj):
    """Raise ParameterError unless every :func:`choice` field holds one of its choices."""
    for f in dataclasses.fields(obj):
        choices = f.metadata.get("choices")
        if choices and getattr(obj, f.name) not in choices:
            allowed = " or ".join(repr(c) for c in choices)
            raise ParameterError(f"{f.name} = {getattr(obj, f.name)!r} must be {allowed}", (f.name,))
