"""The sampled-data analysis: its pieces, its physics, and its agreement with co-simulation."""
import numpy as np
import pytest
from scipy.signal import cont2discrete

from conftest import resolved_scenario, scenario
from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.numerics import rk4_integrate
from fmus.plant.flexjoint import PlantParameters
from orchestrator.analysis import linearization
from orchestrator.analysis import sampled_data as analysis
from orchestrator.experiments import metrics

PLANT = PlantParameters()
KEYS = {"conditions", "eigenvalues", "hurwitz", "spectral_radius", "max_stable_step"}


def analyze(controller="SatPbc", method="euler", **kw):
    params = {} if controller == "PiPbc" else {"observer_method": method}
    return analysis.analyze(resolved_scenario(scenario(controller, params=params, **kw), "t.toml"))


@pytest.mark.parametrize("law", [sat_pbc, sat_int_pbc, pi_pbc])
def test_linear_models_rebuild_the_closed_loop_jacobian(law):
    plant, ctrl = analysis.linear_models(law, law.Parameters(), PLANT)
    J = linearization.closed_loop_jacobian(PLANT, law, law.Parameters())
    assert np.allclose(analysis.continuous_loop(plant, ctrl), J, atol=1e-6 * np.abs(J).max())


def test_zoh_matches_scipy():
    plant, _ = analysis.linear_models(sat_pbc, sat_pbc.Parameters(), PLANT)
    A, B, C = plant
    Phi, Gam = analysis.zoh(A, B, 0.02)
    Ad, Bd, *_ = cont2discrete((A, B, C, np.zeros((C.shape[0], 2))), 0.02, method="zoh")
    assert np.allclose(Phi, Ad, atol=1e-12) and np.allclose(Gam, Bd, atol=1e-12)


@pytest.mark.parametrize("h, max_step", [(0.0105, 1e-3), (0.3, 1e-3), (5e-4, 1e-3)])
def test_controller_map_is_what_the_fmu_integrator_does(h, max_step):
    _, (A_c, B_c, _, _) = analysis.linear_models(sat_int_pbc, sat_int_pbc.Parameters(), PLANT)
    A_d, B_d = analysis.controller_map(A_c, B_c, h, "rk4", max_step)
    x0, y = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2]), np.array([0.01, -0.02, 0.03, 0.01])
    stepped = rk4_integrate(lambda x: list(A_c @ np.array(x) + B_c @ y), list(x0), h, max_step)
    assert np.allclose(A_d @ x0 + B_d @ y, stepped, rtol=1e-12, atol=1e-14)


def test_euler_limit_of_c1_is_the_x_cm_update_limit():
    """With Euler, x_cm's own update x+ = (1 - h R_cm (alpha_m beta_m + K_c)) x goes unstable at h = 2/(...)."""
    limit = analyze(method="euler")["max_stable_step"]
    expected = 2.0 / (25.0 * (0.4 * 1.0 + 5.0))
    assert limit == pytest.approx(expected, rel=0.01)


def test_jacobi_equals_one_sample_of_delay_for_the_static_pi():
    for h in (0.001, 0.01, 0.014):
        a = analyze("PiPbc", h_c=h, algorithm="jacobi")
        b = analyze("PiPbc", h_c=h, delay_steps=1)
        assert a["spectral_radius"] == pytest.approx(b["spectral_radius"], rel=1e-12)
    assert a["max_stable_step"] == pytest.approx(b["max_stable_step"], rel=1e-6)
    assert a["max_stable_step"] < analyze("PiPbc")["max_stable_step"]  # the lag costs stability


def test_analysis_json_keys_and_c3_decoupled_modes():
    result = analyze()
    assert KEYS <= set(result) and result["hurwitz"] and 0 < result["max_stable_step"] < 1
    c3 = analysis.analyze(resolved_scenario(scenario(params={"alpha_l1": 0.0, "alpha_l2": 0.0, "alpha_m1": 1.2,
                                                    "alpha_m2": 1.2}), "t.toml"))
    assert c3["decoupled_states"] == ["x_cl1", "x_cl2"] and c3["hurwitz"]
    assert sum(1 for re, im in c3["eigenvalues"] if re == 0 and im == 0) >= 1


def test_max_stable_step_is_the_first_crossing_of_a_non_monotonic_radius():
    window = analysis.max_stable_step(lambda h: 1.2 if 0.3 < h < 0.45 or h > 0.55 else 0.9)
    assert window == pytest.approx(0.3, rel=1e-5)
    assert analysis.max_stable_step(lambda h: 0.5) is None
    assert analysis.max_stable_step(lambda h: 1.5) == 0.0


@pytest.mark.parametrize("controller, method", [("SatPbc", "euler"), ("SatIntPbc", "euler")])
def test_cosimulation_stops_converging_where_the_analysis_predicts(cosim, controller, method):
    """Runs of the paper's set-up 10 % below and above the predicted limit (rounded to the plant step)."""
    limit = analyze(controller, method)["max_stable_step"]
    for factor, stable in ((0.9, True), (1.1, False)):
        h_c = max(1, round(limit * factor / 1e-3)) * 1e-3
        raw = scenario(controller, h_c=h_c, stop=20.0, params={"observer_method": method})
        raw["output_interval"] = 0.01
        res = cosim(raw)
        radius = analyze(controller, method, h_c=h_c)["spectral_radius"]
        assert (radius < 1.0) == stable
        resolved = resolved_scenario(raw)
        assert metrics.compute(res, resolved.set_point, resolved.controller.model)["converging"] == stable, \
            (controller, h_c)
