"""The stdlib integrators inside the FMUs: order, accuracy, exact landing, failure."""
import math

import pytest

from fmus.numerics import (IntegrationError, Tolerances, bracketed_root, dopri5_hybrid, dopri5_integrate, euler_step,
                           rk4_integrate, rk4_substeps)


def oscillator(x):
    return [x[1], -4.0 * x[0] - 0.3 * x[1]]


def exact(t):
    # x'' + 0.3 x' + 4 x = 0, x(0) = 1, x'(0) = 0
    a, w = 0.15, math.sqrt(4.0 - 0.15**2)
    return math.exp(-a * t) * (math.cos(w * t) + a / w * math.sin(w * t))


def test_rk4_is_fourth_order():
    errors = [abs(rk4_integrate(oscillator, [1.0, 0.0], 2.0, h)[0] - exact(2.0)) for h in (0.02, 0.01)]
    assert 14.0 < errors[0] / errors[1] < 18.0


def test_euler_step_is_one_explicit_update():
    assert euler_step(oscillator, [1.0, 2.0], 0.1) == [1.0 + 0.1 * 2.0, 2.0 + 0.1 * (-4.0 - 0.6)]


def test_rk4_integrate_sub_steps_respect_max_step():
    calls = []
    rk4_integrate(lambda x: calls.append(1) or [0.0], [0.0], 0.0105, 1e-3)
    assert len(calls) == 4 * 11


@pytest.mark.parametrize("duration, max_step, count", [(0.0105, 1e-3, 11), (0.0015, 3e-4, 5), (1e-4, 1e-3, 1),
                                                       (5e-3, 1e-3, 5)])
def test_rk4_substeps_is_the_count_rk4_integrate_takes(duration, max_step, count):
    """0.0015 / 3e-4 is 5.000000000000001 in floating point: still 5 sub-steps."""
    calls = []
    rk4_integrate(lambda x: calls.append(1) or [0.0], [0.0], duration, max_step)
    assert rk4_substeps(duration, max_step) == count == len(calls) // 4


@pytest.mark.parametrize("duration", [1e-3, 0.37, 5.0])
def test_dopri5_meets_tolerance_and_lands_on_the_end(duration):
    x, h_next = dopri5_integrate(oscillator, [1.0, 0.0], duration, 1e-11, 1e-13, 1e-3)
    assert x[0] == pytest.approx(exact(duration), abs=1e-9)
    assert h_next > 0.0


def test_dopri5_reports_blow_up():
    with pytest.raises(IntegrationError):
        dopri5_integrate(lambda x: [x[0] ** 2], [1.0], 2.0, 1e-10, 1e-12, 1e-3)


def test_dopri5_hybrid_locates_events_on_the_continuous_extension():
    """Events at the zeros of the oscillator's x (the mode flips there): each located within 1e-10 s of the
    analytic zero; the state at the end matches the exact solution."""
    a, w = 0.15, math.sqrt(4.0 - 0.15**2)
    zeros = [(math.pi - math.atan(w / a) + k * math.pi) / w for k in range(3)]
    found = []

    def switch(mode, x, hit):
        found.append(x[2])
        return -mode, x

    f = lambda mode, x: oscillator(x) + [1.0]  # noqa: E731 - time as a third component
    events = lambda mode, x: [mode * x[0]]  # noqa: E731
    x, h_next, mode = dopri5_hybrid(f, events, switch, [1.0, 0.0, 0.0], 1.0, 5.0,
                                    Tolerances(rtol=1e-11, atol=1e-13), 1e-3)
    assert found == pytest.approx(zeros, abs=1e-10) and mode == -1.0
    assert x[0] == pytest.approx(exact(5.0), abs=1e-9) and x[2] == pytest.approx(5.0, abs=1e-13)


def test_dopri5_hybrid_stops_chattering():
    """dx/dt = -mode, the mode flipping where x crosses 0: after 0.1 s it would flip forever (a sliding mode)."""
    with pytest.raises(IntegrationError, match="more than 5 mode switches"):
        dopri5_hybrid(lambda m, x: [-m], lambda m, x: [m * x[0]], lambda m, x, hit: (-m, x), [0.1], 1.0, 1.0,
                      Tolerances(), 1e-3, max_switches=5)


@pytest.mark.parametrize("g, a, b, root, calls_at_most", [
    (math.cos, 0.0, 2.0, math.pi / 2, 10),  # simple root: superlinear
    (lambda s: (0.3 - s) ** 3, 0.0, 1.0, 0.3, 100),  # triple root: regula falsi stalls, bisection does not
    (lambda s: -s, 0.0, 1.0, 0.0, 60),  # the root on the bracket's end where g = 0
])
def test_bracketed_root_keeps_a_bracket_of_the_root(g, a, b, root, calls_at_most):
    calls = []
    counted = lambda s: calls.append(s) or g(s)  # noqa: E731
    end = bracketed_root(counted, a, g(a), b, g(b), 1e-12)
    assert g(end) < 0.0 and root <= end <= root + 1e-12 + 1e-15
    assert len(calls) <= calls_at_most
