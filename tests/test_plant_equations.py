"""Eq. sys: port-Hamiltonian structure, energy balance, equilibrium, parameters."""
import math
import random

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmus.parameters import ParameterError
from fmus.plant import flexjoint
from helpers import gradient

P = flexjoint.PlantParameters()


def random_states(n, seed=0):
    rng = random.Random(seed)
    return [[rng.uniform(-3, 3) for _ in range(4)] + [rng.uniform(-0.5, 0.5) for _ in range(4)] for _ in range(n)]


@pytest.mark.parametrize("x", random_states(5))
def test_derivatives_are_the_port_hamiltonian_form(x):
    """dq/dt = grad_p H, dp/dt = -grad_q H - R_2 grad_p H + B tau, with grad H by differences."""
    tau = (0.7, -0.4)
    grad = gradient(lambda z: flexjoint.hamiltonian(P, z), x)
    grad_q, grad_p = grad[:4], grad[4:]
    R2 = np.array([P.D_l1, P.D_l2, P.D_m1, P.D_m2])
    expected = np.concatenate([grad_p, -grad_q - R2 * grad_p + np.array([0.0, 0.0, *tau])])
    assert np.allclose(flexjoint.derivatives(P, x, tau), expected, rtol=1e-7, atol=1e-7)


def test_energy_balance_along_a_trajectory():
    """H(T) - H(0) equals the integral of v_m^T tau - v^T R_2 v along a solution."""

    def tau(t):
        return (1.1 * math.sin(1.3 * t), -0.6 * math.cos(0.7 * t))

    def f(t, z):
        x = list(z[:8])
        dissipated, supplied = flexjoint.power_flows(P, x, tau(t))
        return flexjoint.derivatives(P, x, tau(t)) + (supplied - dissipated,)

    x0 = [0.3, -0.8, 0.1, 0.2, 0.05, -0.1, 0.2, 0.01]
    sol = solve_ivp(f, (0.0, 10.0), x0 + [0.0], method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    for t in np.linspace(0.0, 10.0, 21):
        z = sol.sol(t)
        assert flexjoint.hamiltonian(P, list(z[:8])) - flexjoint.hamiltonian(P, x0) == pytest.approx(z[8], abs=1e-9)


def test_equilibrium_set_is_at_rest():
    """Any q_l = q_m with p = 0 and tau = 0 is an equilibrium, with H = 0 (the set E)."""
    x = [-1.0, 1.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    assert flexjoint.derivatives(P, x, (0.0, 0.0)) == (0.0,) * 8
    assert flexjoint.hamiltonian(P, x) == 0.0


def test_link_inertia_positive_definite_over_configurations():
    for q in np.linspace(-math.pi, math.pi, 73):
        m11, m12, m22 = flexjoint.link_inertia(P, q)
        assert m11 > 0 and m11 * m22 - m12**2 == pytest.approx(P.a1 * P.a2 - (P.b * math.cos(q)) ** 2)
        assert m11 * m22 - m12**2 > 0


def test_momenta_and_velocities_are_inverse():
    x = random_states(1)[0]
    v = flexjoint.velocities(P, x)
    assert flexjoint.momenta(P, x[1], v) == pytest.approx(x[4:8], rel=1e-12)


def test_torque_clipped_at_amplifier_limit():
    assert flexjoint.motor_torque(P, 3.0, -0.5) == (1.2, -0.5)
    lifted = flexjoint.PlantParameters(i_max1=math.inf, k_tau1=2.0)
    assert flexjoint.motor_torque(lifted, 3.0, -3.0) == (6.0, -1.2)


@pytest.mark.parametrize("bad, message", [
    (dict(a1=0.01), "a1\\*a2"),
    (dict(D_m2=-1.0), "D_m2"),
    (dict(k_s1=math.nan), "k_s1"),
    (dict(i_max2=0.0), "i_max2"),
])
def test_invalid_parameters_are_named(bad, message):
    with pytest.raises(ParameterError, match=message):
        flexjoint.PlantParameters(**bad)
