"""The sampled-data analysis: its pieces, its physics, the loop of a scenario's system, and its agreement with
co-simulation."""
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete

from conftest import resolved_scenario, scenario
from orchestrator import cli
from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.numerics import rk4_integrate
from fmus.plant.flexjoint import PlantParameters
from orchestrator.analysis import linearization
from orchestrator.analysis import sampled_data as analysis
from orchestrator.cosim.overrides import apply
from orchestrator.cosim.scenario import ScenarioError, load
from orchestrator.cosim import metrics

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
    stepped = rk4_integrate(lambda P, x, y: tuple(A_c @ np.array(x) + B_c @ y), None, y, list(x0), h, max_step,
                            [0.0] * len(x0), [0.0] * len(x0))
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


# --- the loop of a scenario's system: sensors, delays, timing (orchestrator.analysis.loop)

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
CHANNELS = ("q_l1", "q_l2", "q_m1", "q_m2")
IDEAL_ENCODER = {f"encoder.parameters.counts_{c}": 0 for c in CHANNELS}  # passes its inputs through bit for bit


def from_file(name, values=None, connections=None):
    """The raw dict of ``scenarios/<name>.toml`` with dotted keys set (and its connections replaced)."""
    raw = load(SCENARIOS / f"{name}.toml").raw
    for key, value in (values or {}).items():
        raw = apply(raw, key, value)
    return raw if connections is None else apply(raw, "connections", connections)


def analyze_raw(raw, scan=True):
    return analysis.analyze(resolved_scenario(raw), scan)


def near(limit, factor, unit):
    """factor x limit [s], rounded to a whole number >= 1 of ``unit`` [s] (the plant step)."""
    return round(max(1, round(limit * factor / unit)) * unit, 12)


def converging(cosim, raw):
    """The study's verdict on a co-simulation of ``raw``: ``metrics.compute(...)["converging"]``."""
    resolved = resolved_scenario(raw)
    return metrics.compute(cosim(raw), resolved.set_point, resolved.controller.model)["converging"]


@pytest.mark.parametrize("method, plant_step, stop, expected", [("euler", 0.001, 20.0, 0.0148149),
                                                                ("rk4", 0.01, 40.0, 0.39114)])
def test_half_a_step_of_computation_delay_stops_converging_where_the_analysis_predicts(cosim, method, plant_step,
                                                                                      stop, expected):
    """C1 with [controller.timing] computation_delay = 0.5, run 10 % below and above its predicted limit.

    The master splits the plant step at t_k + h_c / 2. The plant FMU integrates to tolerance inside
    its steps, so rk4's runs (steps of 0.35 and 0.43 s, which need 40 s for the growth to show)
    take a 10 ms plant step: their angles are those of a 1 ms plant step to 2e-10 rad (measured).
    """
    values = {"controller.parameters.observer_method": method, "controller.timing.computation_delay": 0.5}
    limit = analyze_raw(from_file("paper_c1", values))["max_stable_step"]
    assert limit == pytest.approx(expected, rel=1e-4)
    for factor, stable in ((0.9, True), (1.1, False)):
        h_c = near(limit, factor, plant_step)
        raw = from_file("paper_c1", {**values, "plant.step": plant_step, "controller.step": h_c, "stop_time": stop,
                                     "output_interval": h_c})
        assert (analyze_raw(raw, scan=False)["spectral_radius"] < 1.0) == stable, h_c
        assert converging(cosim, raw) == stable, (method, h_c)


def test_without_the_computation_delay_c1_rk4_does_not_converge_at_350_ms(cosim):
    """The limit is 338 ms without the delay and 391 ms with it: at 350 ms the delay decides, in both."""
    raw = from_file("paper_c1", {"controller.step": 0.35, "plant.step": 0.01, "stop_time": 40.0,
                                 "output_interval": 0.35})
    assert analyze_raw(raw, scan=False)["spectral_radius"] > 1.0
    assert not converging(cosim, raw)


def test_enc_c1_has_the_stability_figures_of_paper_c1(capsys):
    """The encoder is unity gain in the linearisation; its quantisation is what the analysis leaves out."""
    printed, data = {}, {}
    for name in ("paper_c1", "enc_c1"):
        assert cli.main(["analyze", str(SCENARIOS / f"{name}.toml")]) == 0
        printed[name] = capsys.readouterr().out
        assert cli.main(["analyze", str(SCENARIOS / f"{name}.toml"), "--json"]) == 0
        data[name] = json.loads(capsys.readouterr().out)
    paper, enc = data["paper_c1"], data["enc_c1"]
    for key in ("conditions", "eigenvalues", "hurwitz", "decoupled_states", "spectral_radius", "max_stable_step",
                "command_delay", "measurement_delay", "computation_delay"):
        assert enc[key] == paper[key], key
    assert enc["max_stable_step"] == pytest.approx(0.33828, rel=1e-5)
    assert (paper["sensors"], paper["left_out"]) == ([], [])
    assert (enc["sensors"], enc["left_out"]) == (["encoder"], ["encoder: quantisation (4096 counts/rev)"])
    assert "left out" not in printed["paper_c1"]
    assert "  left out: encoder: quantisation (4096 counts/rev)\n" in printed["enc_c1"]


def test_under_jacobi_an_ideal_encoder_is_one_sample_of_measurement_delay(cosim):
    """Its outputs depend directly on its inputs, so under jacobi it gives at t_k what it was set at t_{k-1}."""
    jacobi = {"master.algorithm": "jacobi", "stop_time": 0.5}
    encoded = from_file("enc_c1", {**IDEAL_ENCODER, **jacobi})
    delayed = from_file("paper_c1", jacobi, ["controller -> plant"] + [
        {"from": f"plant.{c}", "to": f"controller.{c}", "delay_steps": 1} for c in CHANNELS])
    table = cosim(delayed).table
    assert cosim(encoded).table[table.columns].equals(table)
    a, b = analyze_raw(encoded), analyze_raw(delayed)
    assert a["measurement_delay"] == b["measurement_delay"] == 1 and a["sensors"] == ["encoder"] and not a["left_out"]
    assert (a["spectral_radius"], a["max_stable_step"]) == (b["spectral_radius"], b["max_stable_step"])


@pytest.mark.parametrize("d", [0.0, 0.5])
def test_delays_on_the_measurement_path_count_in_their_sources_steps(cosim, d):
    """2 plant steps (1 ms) before the encoder and 1 encoder step (2 ms) after it: 2 samples of 2 ms.

    With a computation delay too: the plant's exchanges at t_k + d h_c are not steps of its delayed connections.
    """
    steps = {**IDEAL_ENCODER, "controller.step": 0.002, "encoder.step": 0.002, "master.delay_steps": 3,
             "controller.timing.computation_delay": d, "stop_time": 0.5}
    command = {"from": "controller", "to": "plant", "delay_steps": 1}  # instead of master.delay_steps
    encoded = from_file("enc_c1", steps, [{"from": f"plant.{c}", "to": f"encoder.{c}_true", "delay_steps": 2}
                                          for c in CHANNELS] + [{"from": "encoder", "to": "controller",
                                                                 "delay_steps": 1}, command])
    direct = from_file("paper_c1", {k: v for k, v in steps.items() if not k.startswith("encoder")},
                       [{"from": f"plant.{c}", "to": f"controller.{c}", "delay_steps": 4} for c in CHANNELS]
                       + [command])
    table = cosim(direct).table
    assert cosim(encoded).table[table.columns].equals(table)
    result = analyze_raw(encoded, scan=False)
    assert (result["delay_steps"], result["command_delay"], result["measurement_delay"]) == (3, 1, 2)
    assert result["computation_delay"] == d
    resolved = resolved_scenario(encoded)
    law, law_P, plant_P, observer = analysis.loop_parameters(resolved)
    plant, ctrl = analysis.linear_models(law, law_P, plant_P)
    M = analysis.sampled_loop(plant, analysis.reduce(ctrl, analysis.decoupled(ctrl)), 0.002, observer.observer_method,
                              observer.max_step, "gauss-seidel", 1, computation_delay=d, measurement_delay=2)
    assert result["spectral_radius"] == analysis.spectral_radius(M) == analyze_raw(direct, scan=False)["spectral_radius"]


def test_enc_c1_under_jacobi_stops_converging_where_the_analysis_predicts(cosim):
    """The encoder's sample of lag (measurement delay 1, and Jacobi's own on the feedthrough): 217 ms with rk4."""
    limit = analyze_raw(from_file("enc_c1", {"master.algorithm": "jacobi"}))["max_stable_step"]
    assert limit == pytest.approx(0.21741, rel=1e-4)
    for factor, stable in ((0.9, True), (1.1, False)):
        h_c = near(limit, factor, 0.01)
        raw = from_file("enc_c1", {"master.algorithm": "jacobi", "plant.step": 0.01, "controller.step": h_c,
                                   "encoder.step": h_c, "stop_time": 80.0, "output_interval": h_c})
        assert (analyze_raw(raw, scan=False)["spectral_radius"] < 1.0) == stable, h_c
        assert converging(cosim, raw) == stable, h_c


def test_left_out_lists_what_the_scenario_has():
    """And what it lists, the linearisation leaves out: the stability figures stay those of the nominal loop."""
    raw = from_file("enc_c1", {"encoder.parameters.counts_q_m1": 1024, "encoder.parameters.counts_q_m2": 0,
                               "encoder.parameters.noise_std_q_l1": 1e-3, "encoder.parameters.offset_q_m2": 0.01,
                               "controller.timing.jitter": 0.1, "controller.timing.drop_probability": 0.01,
                               "plant.parameters.F_s1": 0.1, "plant.parameters.F_c1": 0.05,
                               "plant.parameters.i_dz2": 0.02})
    result, ideal = analyze_raw(raw, scan=False), analyze_raw(from_file("enc_c1", IDEAL_ENCODER), scan=False)
    assert result["left_out"] == [
        "plant: friction (motor 1: F_s = 0.1, F_c = 0.05 N m), amplifier dead zone (motor 2: 0.02 A)",
        "encoder: quantisation (1024 counts/rev on q_m1; 4096 counts/rev on q_l1, q_l2), noise, offset",
        "controller: jitter (up to 0.1 of a step), dropped samples (probability 0.01)"]
    assert ideal["left_out"] == [] and result["spectral_radius"] == ideal["spectral_radius"]


ENCODED = [f"plant.{c} -> encoder.{c}_true" for c in CHANNELS]


@pytest.mark.parametrize("name, values, connections, message", [
    ("paper_c1", {"plant.step": 0.002}, None,
     "plant.step: 0.002 s does not divide controller.step = 0.001 s: plant would not communicate at every "
     "controller sample (a multi-rate loop)"),
    ("enc_c1", {"encoder.step": 0.002}, None, "encoder.step: 0.002 s does not divide controller.step = 0.001 s"),
    ("enc_c1", {"controller.step": 0.002, "master.algorithm": "jacobi"}, None,
     "encoder.step: under master.algorithm = \"jacobi\", encoder gives what it was set one step (0.001 s) before, "
     "a lag that is not a whole number of controller steps (0.002 s)"),
    ("enc_pi", {"master.algorithm": "jacobi", "controller.parameters.velocity_source": "measured"},
     ENCODED + ["encoder -> controller", "controller -> plant"] + [f"plant.d{c} -> controller.d{c}" for c in CHANNELS],
     "the measured channels have different delays, counting one sample per sensor on the path under jacobi "
     "(1 on q_l1, q_l2, q_m1, q_m2; 0 on dq_l1, dq_l2, dq_m1, dq_m2, in controller steps)"),
    ("enc_pi", {}, None, "controller.parameters.velocity_source: 'difference' estimates the velocities from past "
                         "samples, a discrete-time state that the linearised law does not have"),
    ("enc_c1", {}, ENCODED + ["encoder -> controller", {"from": "controller.i_m1", "to": "plant.i_m1",
                                                         "delay_steps": 1}, "controller.i_m2 -> plant.i_m2"],
     "the commands have different delays (1 on i_m1; 0 on i_m2, in controller steps)"),
    ("enc_c1", {"controller.step": 0.002}, ENCODED[:3] + [
        {"from": "plant.q_m2", "to": "encoder.q_m2_true", "delay_steps": 1}, "encoder -> controller",
        "controller -> plant"],
     "plant.q_m2 -> encoder.q_m2_true (delay_steps = 1): 1 x plant.step (0.001 s) = 0.001 s is not a whole "
     "number of controller steps (0.002 s)"),
    ("enc_c1", {"encoder.timing.computation_delay": 0.5}, None,
     "encoder.timing: the analysis models the controller's sampler only"),
    ("enc_c1", {}, ["plant.q_l1 -> encoder.q_l2_true", "plant.q_l2 -> encoder.q_l1_true"] + ENCODED[2:]
     + ["encoder -> controller", "controller -> plant"],
     "plant.q_l2 -> encoder.q_l1_true: the analysis measures controller.q_l1 from the plant output q_l1, not q_l2"),
    ("enc_c1", {}, ENCODED + ["encoder -> controller", "controller.i_m1 -> plant.i_m2",
                              "controller.i_m2 -> plant.i_m1"],
     "controller.i_m2 -> plant.i_m1: the analysis takes each plant command from the controller output of its name"),
    ("enc_c1", {"encoder.fmu": "SatPbc", "encoder.parameters": {}}, None,
     "encoder: the analysis linearises a loop of plant, controller and sensors (Encoder) between them; encoder is "
     "SatPbc, a controller"),
])
def test_a_loop_the_analysis_cannot_represent_exactly_is_refused(name, values, connections, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        analyze_raw(from_file(name, values, connections), scan=False)
