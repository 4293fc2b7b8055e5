"""The signals that cross between the FMUs, declared once (stdlib only).

A :class:`Signal` is a name, a unit and a description. The plant's outputs,
the controllers' inputs and outputs, and every reader of results (master,
references, cross-check, metrics, plots) take names and units from here or
from the modules that build on it, so no unit is ever guessed from a name.
"""
import collections

Signal = collections.namedtuple("Signal", "name unit description")
Signal.__doc__ = "A signal of an FMU's interface: ``name``, ``unit`` (FMI unit string, '' for none), ``description``."
#: The start value every FMU of flexcosim declares for each of its inputs.
INPUT_START = 0.0

#: Link and motor angles, the plant's position outputs and the controllers' measurements [rad].
ANGLES = (
    Signal("q_l1", "rad", "Link 1 angle"),
    Signal("q_l2", "rad", "Link 2 angle, relative to link 1"),
    Signal("q_m1", "rad", "Motor 1 angle (after the gear)"),
    Signal("q_m2", "rad", "Motor 2 angle (after the gear)"),
)
#: Their rates [rad/s], in the order of :data:`ANGLES`.
RATES = tuple(Signal("d" + s.name, "rad/s", f"Rate of the {s.description[0].lower()}{s.description[1:]}")
              for s in ANGLES)
#: The motor current commands [A]: controller outputs, plant inputs.
COMMANDS = (
    Signal("i_m1", "A", "Motor 1 current command"),
    Signal("i_m2", "A", "Motor 2 current command"),
)
#: The suffix of a sensor's input names: ``q_l1_true`` takes the plant output ``q_l1`` (see :func:`true`).
TRUE_SUFFIX = "_true"
#: The controller's part of the closed-loop storage.
H_C = Signal("H_c", "J", "Controller part of the closed-loop storage (see README)")


def names(signals):
    """The names of a sequence of signals, as a tuple."""
    return tuple(s.name for s in signals)


def measured(signals):
    """The same signals as controller inputs: described as measurements of the plant output of that name."""
    return tuple(Signal(s.name, s.unit, f"Measured {s.name}, from the plant output of that name") for s in signals)


def true(signals):
    """The same signals as a sensor's inputs: ``<name>_true``, the true value of the plant output ``<name>``.

    A sensor's outputs keep the plain names (the controller's inputs); FMI allows one variable per name,
    so its inputs carry the suffix.
    """
    return tuple(Signal(s.name + TRUE_SUFFIX, s.unit,
                        f"True {s.description[0].lower()}{s.description[1:]}: the plant output {s.name}")
                 for s in signals)


def state(name, unit):
    """A controller state reported as an output."""
    return Signal(name, unit, f"Controller state {name}")


def checked_feedthrough(feedthrough, inputs, outputs):
    """A model's direct-feedthrough declaration, checked against its interface and put in its order.

    Parameters
    ----------
    feedthrough : mapping
        Output name -> the names of the inputs that output depends on at the same instant, without
        a step (empty: on none), as an equation module declares it.
    inputs, outputs : sequence of str
        The model's input and output names, in the order of declaration.

    Returns
    -------
    dict
        Output name -> tuple of input names, in the orders of ``outputs`` and ``inputs``.

    Raises
    ------
    ValueError
        The declaration misses an output, names one that is not an output, or names a dependency
        that is not an input (a missing output would read as "depends on every input" in FMI).
    """
    missing, extra = [o for o in outputs if o not in feedthrough], [o for o in feedthrough if o not in outputs]
    if missing or extra:
        raise ValueError(f"a feedthrough declaration names every output once: missing {missing}, not outputs {extra}")
    checked = {}
    for name in outputs:
        wrong = [i for i in feedthrough[name] if i not in inputs]
        if wrong:
            raise ValueError(f"output {name} is declared to depend on {wrong}, which are not inputs")
        checked[name] = tuple(i for i in inputs if i in feedthrough[name])
    return checked
