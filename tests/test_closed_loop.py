"""The continuous-time closed loops: convergence to q*, Lyapunov decrease, linearisation."""
import numpy as np
import pytest

from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.plant import flexjoint
from fmus.plant.flexjoint import PlantParameters
from helpers import gradient
from orchestrator.analysis import linearization
from orchestrator.analysis.reference import closed_loop_rhs, measurements, simulate

PLANT = PlantParameters()
LOOPS = {
    "C1": (sat_pbc, sat_pbc.case_parameters("C1")),
    "C2": (sat_pbc, sat_pbc.case_parameters("C2")),
    "C3": (sat_pbc, sat_pbc.case_parameters("C3")),
    "Prop3": (sat_int_pbc, sat_int_pbc.Parameters()),
    "PI": (pi_pbc, pi_pbc.Parameters()),
}
POSITIONS = ["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]


@pytest.mark.parametrize("name", list(LOOPS))
def test_closed_loop_reaches_the_set_point(name):
    """From rest at q = 0, the robot settles at q* = (-1, 1) (slowest mode: C1, about 23 s)."""
    law, P = LOOPS[name]
    table = simulate(law, P, PLANT, 400.0, output_step=1.0, rtol=1e-9, atol=1e-11)
    final = table.iloc[-1]
    assert np.allclose(final[POSITIONS], [-1.0, 1.0, -1.0, 1.0], atol=1e-4)
    assert np.allclose(final[["plant.dq_l1", "plant.dq_l2", "plant.dq_m1", "plant.dq_m2"]], 0.0, atol=1e-5)
    at_20 = table[table.time == 20.0].iloc[0]
    assert abs(at_20["plant.q_l1"] + 1.0) > 1e-3  # and it is not there yet after the paper's 20 s


@pytest.mark.parametrize("name", ["C1", "C2", "C3"])
def test_h_zeta_never_increases(name):
    """H_zeta = H + H_c is non-increasing along the Prop. 2 closed loop (here |u| <= 1.2 A = i_max)."""
    law, P = LOOPS[name]
    table = simulate(law, P, PLANT, 30.0, output_step=1e-2)
    h_zeta = (table["plant.H"] + table["controller.H_c"]).to_numpy()
    assert h_zeta[0] > 1.0 and h_zeta[-1] < 0.5 * h_zeta[0]
    assert np.max(np.diff(h_zeta)) <= 1e-10


@pytest.mark.parametrize("name", ["C1", "C2", "C3"])
def test_h_zeta_derivative_is_non_positive_at_random_states(name):
    """dH_zeta/dt = grad H_zeta^T F_zeta grad H_zeta <= 0 at any state, not only along one run."""
    law, P = LOOPS[name]
    f = closed_loop_rhs(PLANT, law, P)

    def h_zeta(z):
        x, x_c = list(z[:8]), list(z[8:])
        return flexjoint.hamiltonian(PLANT, x) + law.storage(P, x_c, measurements(PLANT, x, law))

    rng = np.random.default_rng(7)
    for _ in range(200):
        z = rng.uniform(-2, 2, 12)
        grad = gradient(h_zeta, z)
        assert grad @ np.asarray(f(0.0, z)) <= 1e-6


def test_saturated_commands_stay_bounded_along_the_loops():
    for name in ["C1", "C2", "C3", "Prop3"]:
        law, P = LOOPS[name]
        table = simulate(law, P, PLANT, 20.0, output_step=1e-2)
        for i, bound in enumerate(law.bounds(P), start=1):
            assert table[f"controller.i_m{i}"].abs().max() <= bound


@pytest.mark.parametrize("name", ["C1", "C2", "C3", "Prop3"])
def test_paper_matrix_is_the_jacobian_of_the_closed_loop(name):
    law, P = LOOPS[name]
    J = linearization.closed_loop_jacobian(PLANT, law, P)
    A = linearization.paper_matrix(PLANT, P)
    assert A.shape == J.shape == (8 + len(law.STATES),) * 2
    assert np.allclose(J, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())


def test_script_a_of_prop3_is_hurwitz_for_the_papers_gains():
    A = linearization.paper_matrix(PLANT, sat_int_pbc.Parameters())
    assert A.shape == (14, 14)
    assert linearization.is_hurwitz(A)
    unstable = sat_int_pbc.Parameters(K_sigma1=1e-3, alpha_s1=5.0, beta_s1=5.0)
    assert not linearization.is_hurwitz(linearization.paper_matrix(PLANT, unstable))


def test_c3_has_unobservable_x_cl_modes_at_zero():
    """alpha_l = 0 decouples x_cl: two eigenvalues sit exactly at 0 (not Hurwitz, yet q -> q*)."""
    eig = np.linalg.eigvals(linearization.paper_matrix(PLANT, sat_pbc.case_parameters("C3")))
    assert np.sum(np.abs(eig) < 1e-12) == 2
    assert np.all(eig.real[np.abs(eig) >= 1e-12] < 0)
