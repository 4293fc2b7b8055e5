"""The stdlib integrators inside the FMUs: order, accuracy, exact landing, failure."""
import math

import pytest

from fmus.numerics import IntegrationError, dopri5_integrate, euler_step, rk4_integrate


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


@pytest.mark.parametrize("duration", [1e-3, 0.37, 5.0])
def test_dopri5_meets_tolerance_and_lands_on_the_end(duration):
    x, h_next = dopri5_integrate(oscillator, [1.0, 0.0], duration, 1e-11, 1e-13, 1e-3)
    assert x[0] == pytest.approx(exact(duration), abs=1e-9)
    assert h_next > 0.0


def test_dopri5_reports_blow_up():
    with pytest.raises(IntegrationError):
        dopri5_integrate(lambda x: [x[0] ** 2], [1.0], 2.0, 1e-10, 1e-12, 1e-3)
