"""What the FMUs do with wrong calls and bad values: the checks and the words (stdlib only).

The FMU glue (:mod:`fmus.glue`) uses these checks so that every FMI call
returns a defined result, and the host (:mod:`orchestrator.cosim.master`)
reads the same words back from the FMUs' log messages. See
``NOTES-fmu-faults.md`` for the status each call returns.
"""
import math

#: Written into the log message of any FMI call that a KeyboardInterrupt cut short; a doStep that
#: reports it returns a non-OK status, and the master re-raises KeyboardInterrupt when it reads it.
INTERRUPTED = "interrupted by KeyboardInterrupt"

#: The one key of what getFMUstate or deSerializeFMUstate return when they cannot return a state;
#: its value says why, and setFMUstate refuses it with that reason.
NOT_A_STATE = "flexcosim: not an FMU state"
_INF = math.inf


class StateError(ValueError):
    """What setFMUstate was given is not a state of this FMU; the message says why."""


def is_number(value):
    """True for an int or a float that is not a bool.

    Parameters
    ----------
    value : object

    Returns
    -------
    bool
    """
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def step_problem(current_time, step_size):
    """Why ``(current_time, step_size)`` is not a communication step, or '' if it is one.

    Parameters
    ----------
    current_time : float
        The communication point the step starts from [s]; must be finite.
    step_size : float
        The step [s]; must be finite and > 0 (0, negative, NaN and infinite steps are refused).

    Returns
    -------
    str
    """
    if type(step_size) is float and type(current_time) is float and 0.0 < step_size < _INF and -_INF < current_time < _INF:
        return ""  # the usual call, two finite floats (the checks below give the same answer)
    if not (is_number(step_size) and math.isfinite(step_size) and step_size > 0.0):
        return f"the step size {step_size!r} must be finite and > 0"
    if not (is_number(current_time) and math.isfinite(current_time)):
        return f"the time {current_time!r} must be finite"
    return ""


def _show(value, width=60):
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _checked(name, value, expected, finite):
    """``value`` converted to the type of ``expected``; StateError if it does not fit."""
    if isinstance(expected, list):
        if not isinstance(value, list) or len(value) != len(expected):
            raise StateError(f"{name} must be a list of {len(expected)} values, not {_show(value)}")
        return [_checked(f"{name}[{k}]", v, e, finite) for k, (v, e) in enumerate(zip(value, expected))]
    if isinstance(expected, bool):
        if not isinstance(value, bool):
            raise StateError(f"{name} must be true or false, not {_show(value)}")
        return value
    if isinstance(expected, float):
        if not is_number(value):
            raise StateError(f"{name} must be a number, not {_show(value)}")
        if finite and not math.isfinite(value):
            raise StateError(f"{name} = {value!r} must be finite")
        return float(value)
    if isinstance(expected, str):
        if not isinstance(value, str):
            raise StateError(f"{name} must be a string, not {_show(value)}")
        return value
    raise StateError(f"{name}: this FMU cannot restore a value of type {type(expected).__name__}")


def checked_state(state, template, finite=()):
    """The values of an FMU state, checked against the instance's own state.

    Parameters
    ----------
    state : object
        What setFMUstate was given: a dict from getFMUstate or deSerializeFMUstate, or anything else.
    template : dict
        The instance's current state: it fixes the exact keys, each value's type and each list's length.
    finite : collection of str
        Keys whose values (each element, for a list) must be finite.

    Returns
    -------
    dict
        A fresh copy of the values, ints converted to float where the template holds a float.

    Raises
    ------
    StateError
        The state is a :data:`NOT_A_STATE` marker, not a dict, has other keys, or a value does not fit.
    """
    if isinstance(state, dict) and NOT_A_STATE in state:
        raise StateError(str(state[NOT_A_STATE]))
    if not isinstance(state, dict):
        raise StateError(f"an FMU state is a JSON object, not {_show(state)}")
    missing, unexpected = sorted(set(template) - set(state)), sorted(set(state) - set(template), key=str)
    if missing or unexpected:
        raise StateError(f"its keys are not this FMU's: missing {_show(missing)}, unexpected {_show(unexpected)}")
    return {name: _checked(name, state[name], expected, name in finite) for name, expected in template.items()}
