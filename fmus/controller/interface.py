"""What every controller FMU shares: its outputs and how its states advance (stdlib only).

A law module (``pi_pbc``, ``sat_pbc``, ``sat_int_pbc``) gives the equations;
this module assembles the controller's output vector from them once, for the
FMU glue and for the references alike, with its direct feedthrough, and
declares the options of the observer that advances the states over a
communication step.
"""
import dataclasses
import functools

from ..numerics import euler_step, rk4_integrate
from ..parameters import choice, param, require, require_choices
from ..signals import COMMANDS, H_C


@dataclasses.dataclass(frozen=True)
class ObserverOptions:
    """How a controller with states advances them over one communication step."""

    observer_method: str = choice(
        "rk4", ("rk4", "euler"),
        "How the controller states advance over a step: 'rk4' (the ODE with inputs held)"
        " or 'euler' (one explicit Euler update, as a digital controller)")
    max_step: float = param(1e-3, "s", "Longest RK4 sub-step of observer_method 'rk4'", minimum=0.0)

    def __post_init__(self):
        require_choices(self)
        require(self, ("max_step",))


def velocity_signals(law):
    """The velocities a law reports as outputs: its ``VELOCITY_SIGNALS`` (a law that may estimate them), else none."""
    return getattr(law, "VELOCITY_SIGNALS", ())


@functools.cache  # the same tuple of functions for every evaluation
def output_groups(law):
    """The controller's outputs in groups that are computed apart: ``((signals, compute), ...)``, in order.

    ``compute(P, x_c, y)`` gives the values of its signals for states ``x_c`` and measurements ``y``:
    the commands (:func:`control`), the states themselves, H_c (``storage``), and the velocities the law
    uses, which it takes as the last entries of ``y``, measured or estimated, and reports as they are.
    """
    n_v = len(velocity_signals(law))
    groups = [(COMMANDS, law.control), (law.STATE_SIGNALS, _states), ((H_C,), _storage(law))]
    if n_v:
        groups.append((velocity_signals(law), lambda P, x_c, y: y[len(y) - n_v:]))
    return tuple((signals, compute) for signals, compute in groups if signals)


def _states(P, x_c, y):
    return x_c


def _storage(law):
    return lambda P, x_c, y: (law.storage(P, x_c, y),)


def output_signals(law):
    """The controller's outputs: the commands, the states, H_c, the velocities (the order of :func:`outputs`)."""
    return tuple(signal for signals, _ in output_groups(law) for signal in signals)


def options(law):
    """The FMU option classes of a law: :class:`ObserverOptions` when it has states, else none."""
    return (ObserverOptions,) if law.STATES else ()


def fmu_parameters(law):
    """The controller FMU's parameter classes, in the order it declares them: the law's, then the options."""
    return (law.Parameters,) + options(law)


def feedthrough(law):
    """Direct feedthrough of every output of :func:`output_signals`: name -> the inputs it depends on at once.

    The commands and H_c as the law's ``FEEDTHROUGH`` declares; a state output is the state itself,
    which only a step changes, so it depends on no input.
    """
    return {**dict.fromkeys(law.STATES, ()), **law.FEEDTHROUGH}


def outputs(law, P, x_c, y):
    """Every output of :func:`output_signals`, in order, for states ``x_c`` and measurements ``y`` (:func:`output_groups`)."""
    values = []
    for _, compute in output_groups(law):
        values += compute(P, x_c, y)
    return values


def advance_states(state_derivative, P, y, x_c, h, observer_method, max_step, z, out):
    """A controller's states over one step of length ``h`` with its measurements ``y`` held.

    Parameters
    ----------
    state_derivative : callable
        The law's ``state_derivative(P, x_c, y)``.
    P : object
        The law's parameters.
    y : sequence of float
        The measurements, in the law's order.
    x_c : sequence of float
        The states at the start.
    h : float
        The step [s].
    observer_method : str
        ``"euler"``: one explicit Euler update, as a digital controller; ``"rk4"``: the held
        continuous law, in RK4 sub-steps of at most ``max_step``.
    max_step : float
        The longest RK4 sub-step [s].
    z, out : sequence of float
        Buffers of the length of ``x_c`` (``out`` may be ``x_c``).

    Returns
    -------
    sequence of float
        ``out``, the states at the end.
    """
    if observer_method == "euler":
        return euler_step(state_derivative, P, y, x_c, h, out)
    return rk4_integrate(state_derivative, P, y, x_c, h, max_step, z, out)
