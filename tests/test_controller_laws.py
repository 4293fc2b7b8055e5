"""Props. 1-3 as equations: structure, saturation bounds, equilibrium, gain conditions."""
import math
import random

import numpy as np
import pytest

from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc, saturation
from fmus.parameters import ParameterError
from fmus.plant.flexjoint import PlantParameters
from helpers import gradient

PLANT = PlantParameters()
SATURATED = [
    (sat_pbc, sat_pbc.case_parameters("C1")),
    (sat_pbc, sat_pbc.case_parameters("C2")),
    (sat_pbc, sat_pbc.case_parameters("C3")),
    (sat_int_pbc, sat_int_pbc.Parameters()),
]
EXTREME = [0.0, 1e-3, -2.5, 40.0, -1e6, 1e308, -math.inf, math.inf, math.nan]


@pytest.mark.parametrize("law, P", SATURATED)
def test_saturation_bounds_hold_for_any_input_and_state(law, P):
    rng = random.Random(3)
    bound = law.bounds(P)
    for _ in range(2000):
        y = [rng.choice(EXTREME) if rng.random() < 0.3 else rng.uniform(-5, 5) for _ in law.INPUTS]
        x_c = [rng.choice(EXTREME) if rng.random() < 0.3 else rng.uniform(-50, 50) for _ in law.STATES]
        u = law.control(P, x_c, y)
        assert all(abs(ui) <= bi for ui, bi in zip(u, bound)), (y, x_c, u)


def test_bounds_are_the_sum_of_the_alphas():
    P = sat_int_pbc.Parameters()
    assert sat_int_pbc.bounds(P) == pytest.approx((0.6 + 0.25 + 0.35, 0.3 + 0.6 + 0.3))
    assert sat_pbc.bounds(sat_pbc.case_parameters("C3")) == (1.2, 1.2)


@pytest.mark.parametrize("case", ["C1", "C2", "C3"])
def test_prop2_is_gradient_of_the_storage(case):
    """u = -grad_{q_l} H_c - grad_{q_m} H_c, dx_cl = -R_cl grad_{x_cl} H_c, dx_cm = -R_cm grad_{x_cm} H_c."""
    P = sat_pbc.case_parameters(case)
    rng = random.Random(1)
    for _ in range(5):
        y = [rng.uniform(-2, 2) for _ in range(4)]
        x_c = [rng.uniform(-1, 1) for _ in range(4)]
        g_y = gradient(lambda v: sat_pbc.storage(P, x_c, v), y)
        g_x = gradient(lambda v: sat_pbc.storage(P, v, y), x_c)
        u = np.array(sat_pbc.control(P, x_c, y))
        assert np.allclose(u, -g_y[:2] - g_y[2:], atol=1e-7)
        R = np.array([P.R_cl1, P.R_cl2, P.R_cm1, P.R_cm2])
        assert np.allclose(sat_pbc.state_derivative(P, x_c, y), -R * g_x, atol=1e-6)
        assert np.allclose(g_y[:2], g_x[:2], atol=1e-7)  # grad_{q_l} Phi_l = grad_{x_cl} Phi_l


@pytest.mark.parametrize("law, P", SATURATED + [(pi_pbc, pi_pbc.Parameters())])
def test_set_point_is_an_equilibrium_of_the_controller(law, P):
    y = [P.q_ref1, P.q_ref2] * 2 + [0.0] * (len(law.INPUTS) - 4)
    x_c = [0.0] * len(law.STATES)
    assert law.control(P, x_c, y) == pytest.approx((0.0, 0.0), abs=0.0)
    assert law.state_derivative(P, x_c, y) == (0.0,) * len(law.STATES)
    assert law.storage(P, x_c, y) == 0.0


def test_potential_is_stable_for_large_arguments():
    assert saturation.potential(0.8, 2.0, 1e6) == pytest.approx(0.4 * (2e6 - math.log(2.0)))
    assert saturation.potential(0.8, 2.0, -3.0) == pytest.approx(0.4 * math.log(math.cosh(6.0)))
    assert saturation.hessian(0.8, 2.0, 0.3) == pytest.approx(1.6 / math.cosh(0.6) ** 2)


def test_pi_law_is_eq_upi():
    P = pi_pbc.Parameters()
    y = [0.1, 0.2, -0.3, 0.4, 1.0, -2.0, 0.5, 0.25]
    expected = (-P.K_Pm1 * 0.5 - P.K_I1 * (-0.3 + 1.0) - P.K_Pl1 * 1.0,
                -P.K_Pm2 * 0.25 - P.K_I2 * (0.4 - 1.0) - P.K_Pl2 * -2.0)
    assert pi_pbc.control(P, [], y) == pytest.approx(expected)


def test_default_gains_satisfy_pigains_and_schurzeta():
    for law, P in [(pi_pbc, pi_pbc.Parameters())] + SATURATED:
        margins = law.gain_conditions(P, PLANT)
        assert margins and all(m > 0 for m in margins.values()), margins


def test_violated_gains_are_reported():
    pi_margins = pi_pbc.gain_conditions(pi_pbc.Parameters(K_Pl2=0.5), PLANT)
    assert pi_margins["D_m2 + K_Pm2 - K_Pl2^2/(4 D_l2) > 0"] == pytest.approx(0.136 + 0.5 - 0.25 / 0.12)
    assert pi_margins["D_m2 + K_Pm2 - K_Pl2^2/(4 D_l2) > 0"] < 0
    sat_margins = sat_pbc.gain_conditions(sat_pbc.Parameters(R_cl1=5.0), PLANT)
    assert sat_margins["R_cl1 - (1/D_l1 + 1/D_m1)/4 > 0"] == pytest.approx(5.0 - 0.25 * (1 / 0.038 + 1 / 8.435))
    assert sat_margins["R_cl1 - (1/D_l1 + 1/D_m1)/4 > 0"] < 0


@pytest.mark.parametrize("cls, bad, name", [
    (sat_pbc.Parameters, dict(beta_l1=0.0), "beta_l1"),
    (sat_pbc.Parameters, dict(alpha_m2=-0.1), "alpha_m2"),
    (sat_pbc.Parameters, dict(K_c1=math.inf), "K_c1"),
    (sat_int_pbc.Parameters, dict(K_sigma2=0.0), "K_sigma2"),
    (pi_pbc.Parameters, dict(K_I1=-1.0), "K_I1"),
])
def test_invalid_gains_are_named(cls, bad, name):
    with pytest.raises(ParameterError, match=name):
        cls(**bad)
