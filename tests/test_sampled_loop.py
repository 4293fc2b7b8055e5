"""The sampled loop's matrix with command, computation and measurement delays, against the time domain."""
import collections
import pathlib

import numpy as np
import pytest
import tomllib
from scipy.integrate import solve_ivp

from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.numerics import rk4_integrate
from fmus.plant.flexjoint import PlantParameters
from orchestrator.analysis import sampled_data as analysis

PLANT = PlantParameters()
C1 = pathlib.Path(__file__).parent.parent / "scenarios" / "paper_c1.toml"


def models(law, reduced=False, P=None):
    plant, ctrl = analysis.linear_models(law, P or law.Parameters(), PLANT)
    return plant, (analysis.reduce(ctrl, analysis.decoupled(ctrl)) if reduced else ctrl)


def sampled_loop_before(plant, controller, h, method, max_step, algorithm="gauss-seidel", delay=0):
    """The function as it was before the computation and measurement delays (commit 9193e02), verbatim."""
    (A_p, B_p, C_p), (A_c, B_c, C_c, D_c) = plant, controller
    Phi, Gam = analysis.zoh(A_p, B_p, h)
    A_d, B_d = analysis.controller_map(A_c, B_c, h, method, max_step)
    n_p, n_c, n_y, n_u = A_p.shape[0], A_c.shape[0], C_p.shape[0], B_p.shape[1]
    n_w = n_y if algorithm == "jacobi" else 0
    n = n_p + n_c + n_w + delay * n_u
    P, X, W = slice(0, n_p), slice(n_p, n_p + n_c), slice(n_p + n_c, n_p + n_c + n_w)
    U = [slice(n_p + n_c + n_w + i * n_u, n_p + n_c + n_w + (i + 1) * n_u) for i in range(delay)]
    u_k = np.zeros((n_u, n))
    u_k[:, X] = C_c
    if n_w:
        u_k[:, W] = D_c
    else:
        u_k[:, P] = D_c @ C_p
    applied = np.zeros((n_u, n))
    if delay:
        applied[:, U[-1]] = np.eye(n_u)
    else:
        applied = u_k
    M = np.zeros((n, n))
    M[P] = Gam @ applied
    M[P, P] += Phi
    M[X, X] = A_d
    M[X, P] = B_d @ C_p
    if n_w:
        M[W, P] = C_p
    for i, block in enumerate(U):
        M[block] = u_k if i == 0 else np.eye(n_u, n, U[i - 1].start)
    return M


def simulate(plant, controller, h, method, max_step, algorithm, delay, d, D_y, z0, K):
    """K samples of the linear loop in the time domain, step by step as the master runs them.

    The plant by solve_ivp (tight tolerances) with the command switching at t_k + d h, the
    controller as its FMU steps (Euler update or :func:`fmus.numerics.rk4_integrate`),
    buffers for the connection delays. The state z is unpacked from and packed into the
    layout of :func:`sampled_loop`: (x_p, x_c, y_1..y_m, u_1..u_n), y_i = y_{k-i}, u_i = u_{k-i}.
    """
    (A_p, B_p, C_p), (A_c, B_c, C_c, D_c) = plant, controller
    n_p, n_c, n_y, n_u = A_p.shape[0], A_c.shape[0], C_p.shape[0], B_p.shape[1]
    jacobi = algorithm == "jacobi"
    m, n = D_y + jacobi, delay + (d > 0)
    x_p, x_c = z0[:n_p], z0[n_p:n_p + n_c]
    ys = [z0[n_p + n_c + i * n_y:][:n_y] for i in range(m)]  # y_{k-1}, y_{k-2}, ...
    us = [z0[n_p + n_c + m * n_y + i * n_u:][:n_u] for i in range(n)]  # u_{k-1}, ...
    to_ctrl = collections.deque(reversed(ys[:D_y]))  # the measurement connection, oldest first
    ctrl_input = ys[D_y] if jacobi else None  # what the controller was given last
    to_plant = collections.deque(reversed(us[:delay]))  # the command connection, oldest first
    last = us[delay] if d > 0 else None  # the command the plant got last

    def plant_over(x, u, duration):
        if duration <= 0.0:
            return x
        sol = solve_ivp(lambda t, v: A_p @ v + B_p @ u, (0.0, duration), x, method="DOP853",
                        rtol=1e-13, atol=1e-15)
        return sol.y[:, -1]

    for _ in range(K):
        y = C_p @ x_p
        to_ctrl.append(y)
        y_conn = to_ctrl.popleft()
        if jacobi:  # the output is read before the new input is set
            u = C_c @ x_c + D_c @ ctrl_input
            ctrl_input = y_conn
        else:
            ctrl_input = y_conn
            u = C_c @ x_c + D_c @ ctrl_input
        to_plant.append(u)
        new = to_plant.popleft()
        x_p = plant_over(plant_over(x_p, last, d * h), new, (1.0 - d) * h)
        last = new
        if n_c and method == "euler":
            x_c = x_c + h * (A_c @ x_c + B_c @ ctrl_input)
        elif n_c:
            n = len(x_c)
            x_c = np.array(rk4_integrate(lambda P, x, y_in: tuple(A_c @ np.array(x) + B_c @ y_in), None, ctrl_input,
                                         list(x_c), h, max_step, [0.0] * n, [0.0] * n))
    held_y = list(reversed(to_ctrl)) + ([ctrl_input] if jacobi else [])
    held_u = list(reversed(to_plant)) + ([last] if d > 0 else [])
    return np.concatenate([x_p, x_c, *held_y, *held_u])


@pytest.mark.parametrize("law, method", [(sat_pbc, "euler"), (sat_pbc, "rk4"), (sat_int_pbc, "rk4"), (pi_pbc, "rk4")])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_no_computation_or_measurement_delay_gives_the_matrix_of_before_bit_for_bit(law, method, algorithm):
    plant, ctrl = models(law, reduced=True)
    for h in (0.001, 0.0105, 0.3):
        for delay in (0, 1, 3):
            before = sampled_loop_before(plant, ctrl, h, method, 1e-3, algorithm, delay)
            now = analysis.sampled_loop(plant, ctrl, h, method, 1e-3, algorithm, delay)
            explicit = analysis.sampled_loop(plant, ctrl, h, method, 1e-3, algorithm, delay,
                                             computation_delay=0.0, measurement_delay=0)
            assert now.shape == before.shape and now.tobytes() == before.tobytes()
            assert explicit.tobytes() == before.tobytes()


@pytest.mark.parametrize("law, method, h, algorithm, delay, d, D_y", [
    (sat_pbc, "rk4", 0.3, "gauss-seidel", 0, 0.3, 0),  # near C1's rk4 limit, where d matters
    (sat_pbc, "euler", 0.01, "jacobi", 1, 0.5, 2),
    (sat_pbc, "rk4", 0.02, "gauss-seidel", 2, 0.0, 1),
    (sat_int_pbc, "rk4", 0.05, "jacobi", 0, 0.7, 1),
    (sat_int_pbc, "euler", 0.004, "gauss-seidel", 1, 0.9, 0),
    (pi_pbc, "rk4", 0.005, "gauss-seidel", 2, 0.25, 1),  # no controller states
    (pi_pbc, "rk4", 0.005, "jacobi", 0, 0.6, 0),
])
def test_the_matrix_is_the_time_domain_loop(law, method, h, algorithm, delay, d, D_y):
    """K samples of a time-domain simulation from a random state give M^K z0, to 1e-9 relative."""
    plant, ctrl = models(law)
    M = analysis.sampled_loop(plant, ctrl, h, method, 1e-3, algorithm, delay, computation_delay=d,
                              measurement_delay=D_y)
    z0 = np.random.default_rng(7).normal(size=M.shape[0])
    K = 6
    expected = np.linalg.matrix_power(M, K) @ z0
    got = simulate(plant, ctrl, h, method, 1e-3, algorithm, delay, d, D_y, z0, K)
    assert got.shape == expected.shape
    assert np.linalg.norm(got - expected) <= 1e-9 * np.linalg.norm(expected)


def test_split_zoh_adds_up_to_the_whole_hold():
    (A, B, _), _ = models(sat_pbc)
    Phi, Gam = analysis.zoh(A, B, 0.02)
    for d in (0.0, 0.3, 1.0):
        Phi_s, G1, G2 = analysis.split_zoh(A, B, 0.02, d)
        assert np.allclose(Phi_s, Phi, rtol=1e-12, atol=1e-14) and np.allclose(G1 + G2, Gam, rtol=1e-12, atol=1e-15)
    assert not analysis.split_zoh(A, B, 0.02, 0.0)[1].any() and not analysis.split_zoh(A, B, 0.02, 1.0)[2].any()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("delay", [0, 2])
def test_a_computation_delay_near_one_step_is_one_more_sample_of_delay(algorithm, delay):
    plant, ctrl = models(sat_pbc, reduced=True)
    for h in (0.001, 0.05, 0.3):
        almost = analysis.sampled_loop(plant, ctrl, h, "rk4", 1e-3, algorithm, delay, computation_delay=1 - 1e-9)
        whole = analysis.sampled_loop(plant, ctrl, h, "rk4", 1e-3, algorithm, delay + 1)
        assert almost.shape == whole.shape
        assert np.abs(almost - whole).max() < 1e-8 * np.abs(whole).max()
        assert analysis.spectral_radius(almost) == pytest.approx(analysis.spectral_radius(whole), abs=1e-7)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_sample_of_delay_on_either_path_has_the_same_eigenvalues(algorithm):
    """The controller is linear and time-invariant: delaying its input or its output is the same loop."""
    plant, ctrl = models(sat_int_pbc, reduced=True)
    for h in (0.002, 0.05):
        ev_y = np.linalg.eigvals(analysis.sampled_loop(plant, ctrl, h, "rk4", 1e-3, algorithm, measurement_delay=1))
        ev_u = np.linalg.eigvals(analysis.sampled_loop(plant, ctrl, h, "rk4", 1e-3, algorithm, delay=1))
        nonzero = [np.sort_complex(ev[np.abs(ev) > 1e-6]) for ev in (ev_y, ev_u)]
        assert nonzero[0].shape == nonzero[1].shape and np.allclose(*nonzero, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("kw", [{"delay": -1}, {"delay": 1.0}, {"measurement_delay": -2}, {"delay": True},
                                {"computation_delay": 1.0}, {"computation_delay": -0.1},
                                {"computation_delay": float("nan")}])
def test_bad_timing_is_refused(kw):
    plant, ctrl = models(pi_pbc)
    with pytest.raises(ValueError):
        analysis.sampled_loop(plant, ctrl, 0.01, "rk4", 1e-3, **kw)


def c1_limits(method, algorithm):
    raw = tomllib.loads(C1.read_text())
    params = {k: v for k, v in raw["controller"]["parameters"].items() if k != "observer_method"}
    plant, ctrl = models(sat_pbc, reduced=True, P=sat_pbc.Parameters(**params))

    def limit(**kw):
        return analysis.max_stable_step(lambda h: analysis.spectral_radius(
            analysis.sampled_loop(plant, ctrl, h, method, 1e-3, algorithm, **kw)))

    return limit(), limit(computation_delay=0.5), limit(delay=1)


def test_c1_limits_with_half_a_step_of_computation_delay():
    """Case C1 (scenarios/paper_c1.toml), Gauss-Seidel, max_step 1e-3; figures to be checked by co-simulation.

    euler: the limit is the x_cm update's own, h = 2/(R_cm (alpha_m beta_m + K_c)) = 2/135 s, whatever the
    delay (it moves by 2e-7 s). rk4: at d = 0 a real eigenvalue leaves through -1 at h = 0.338 s; half a
    step of computation delay damps that alternation, and the loop goes unstable later (0.391 s), through a
    complex pair at about 3.1 rad/s; a whole sample of delay brings the limit down to 0.326 s.
    """
    none, half, whole = c1_limits("euler", "gauss-seidel")
    assert none == pytest.approx(2 / 135, rel=1e-4) and half == pytest.approx(2 / 135, rel=1e-4)
    assert whole == pytest.approx(2 / 135, rel=1e-4)
    assert none < half  # by 2e-7 s: the delay does not make the loop less stable
    none, half, whole = c1_limits("rk4", "gauss-seidel")
    assert none == pytest.approx(0.3383, rel=1e-3) and half == pytest.approx(0.3911, rel=1e-3)
    assert whole == pytest.approx(0.3255, rel=1e-3)
    assert whole < none < half


def test_c1_limits_under_jacobi_shrink_with_the_computation_delay():
    none, half, whole = c1_limits("rk4", "jacobi")
    assert whole < half < none
    assert none == pytest.approx(0.3679, rel=1e-3) and half == pytest.approx(0.2744, rel=1e-3)
