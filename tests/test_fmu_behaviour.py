"""The FMUs stepped through fmpy agree with the equations, keep their state, and coexist."""
import math

import numpy as np
import pytest

from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.numerics import dopri5_integrate, euler_step, rk4_integrate
from fmus.plant import flexjoint
from fmus.signals import ANGLES, RATES, names
from orchestrator.cosim.instance import FmuError, FmuInstance
from orchestrator.registry import MODELS

Q, DQ = list(names(ANGLES)), list(names(RATES))
PLANT_OUT = list(names(flexjoint.OUTPUTS))
LAWS = {name: m.equations for name, m in MODELS.items() if m.kind == "controller"}


def closed_loop(plant, controller, inputs, steps, h):
    """Gauss-Seidel sampled loop; returns the plant and controller outputs at each step."""
    outs = controller.names("output")
    rows = []
    for k in range(steps):
        controller.set(inputs, plant.get(inputs))
        plant.set(["i_m1", "i_m2"], controller.get(["i_m1", "i_m2"]))
        rows.append(plant.get(PLANT_OUT) + controller.get(outs))
        plant.step(k * h, h)
        controller.step(k * h, h)
    return np.array(rows)


def test_plant_agrees_with_its_equations_called_directly(open_fmu):
    plant = open_fmu("FlexJointPlant", parameters={"q_l2_0": 0.4, "dq_m1_0": 0.3})
    P = flexjoint.PlantParameters()
    x = [0.0, 0.4, 0.0, 0.0] + list(flexjoint.momenta(P, 0.4, (0.0, 0.0, 0.3, 0.0)))
    h_next = 1e-3
    for k in range(50):
        i_m = (1.5 * math.sin(0.1 * k), -0.3)
        plant.set(["i_m1", "i_m2"], i_m)
        tau = flexjoint.motor_torque(P, *i_m)
        x, h_next, _ = dopri5_integrate(flexjoint.derivatives, P, tau, list(x), 0.01, 1e-10, 1e-12, h_next,
                                        [0.0] * 8, [0.0] * 8)
        plant.step(0.01 * k, 0.01)
        expected = x[:4] + list(flexjoint.velocities(P, x)) + [flexjoint.hamiltonian(P, x), *tau] + [0.0] * 5
        assert plant.get(PLANT_OUT) == pytest.approx(expected, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("model", ["SatPbc", "SatIntPbc"])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_controller_agrees_with_its_law_called_directly(open_fmu, model, method):
    law = LAWS[model]
    ctrl = open_fmu(model, parameters={"observer_method": method, "max_step": 2e-3})
    P = law.Parameters()
    x_c = [0.0] * len(law.STATES)
    for k in range(30):
        y = [0.1 * k * s for s in (-0.1, 0.2, -0.05, 0.15)]
        ctrl.set(list(law.INPUTS), y)
        assert ctrl.get(["i_m1", "i_m2"]) == pytest.approx(law.control(P, x_c, y), rel=1e-15)
        assert ctrl.get(["H_c"])[0] == pytest.approx(law.storage(P, x_c, y), rel=1e-15)
        assert ctrl.get(list(law.STATES)) == pytest.approx(x_c, rel=1e-15)
        n, f = len(x_c), law.state_derivative
        x_c = euler_step(f, P, y, x_c, 0.005, [0.0] * n) if method == "euler" else \
            rk4_integrate(f, P, y, x_c, 0.005, 2e-3, [0.0] * n, [0.0] * n)
        ctrl.step(0.005 * k, 0.005)


def test_pi_controller_is_a_static_law(open_fmu):
    ctrl = open_fmu("PiPbc", parameters={"K_I1": 2.0})
    P = pi_pbc.Parameters(K_I1=2.0)
    y = [0.2, 0.5, -0.3, 0.9, 0.1, -0.2, 0.3, 0.05]
    ctrl.set(list(pi_pbc.INPUTS), y)
    ctrl.step(0.0, 0.1)
    assert ctrl.get(["i_m1", "i_m2", "H_c"]) == pytest.approx([*pi_pbc.control(P, [], y), pi_pbc.storage(P, [], y)])


#: Per model, parameters and inputs that make every output group compute something (friction, an estimator).
GROUP_CASES = {
    "FlexJointPlant": ({"F_s1": 0.5, "F_c1": 0.4, "dq_l2_0": 0.3}, {"i_m1": 0.3, "i_m2": -0.2}),
    "SatPbc": ({}, {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96}),
    "SatIntPbc": ({}, {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96}),
    "PiPbc": ({"velocity_source": "filtered"}, {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96}),
}


@pytest.mark.parametrize("fmi", (2, 3))
@pytest.mark.parametrize("model", list(GROUP_CASES))
def test_an_output_read_alone_is_the_one_read_with_all(open_fmu, fmu3_root, model, fmi):
    """Each output read on its own (its group computed apart) equals, bit for bit, the same output read
    with all the others (all computed at once), and the outputs read half first, then the rest without
    a change between (some groups apart, then the others), at the start and after steps with changing
    inputs."""
    parameters, inputs = GROUP_CASES[model]
    path = fmu3_root / "fmi3" / f"{model}.fmu" if fmi == 3 else None
    together, alone, halves = (open_fmu(model, parameters=parameters, path=path) for _ in range(3))
    outputs = together.names("output")
    for k in range(4):
        values = [v + 0.05 * k for v in inputs.values()]
        for inst in (together, alone, halves):
            inst.set(list(inputs), values)
        all_at_once = together.get(outputs)
        one_by_one = []
        for name in outputs:
            alone.set(list(inputs), values)  # a change: nothing computed is kept
            one_by_one += alone.get([name])
        half = len(outputs) // 2
        in_halves = halves.get(outputs[half:]) + halves.get(outputs[:half])
        assert repr(one_by_one) == repr(all_at_once) == repr(in_halves[-half:] + in_halves[:-half])
        for inst in (together, alone, halves):
            inst.step(0.01 * k, 0.01)


def test_outputs_are_direct_feedthrough(open_fmu):
    ctrl = open_fmu("SatPbc")
    before = ctrl.get(["i_m1"])[0]
    ctrl.set(["q_l1"], [0.5])
    assert ctrl.get(["i_m1"])[0] != before  # changed without a doStep


def test_plant_matches_a_tight_reference_at_1ms(open_fmu):
    """20 s of piecewise-constant inputs at a 1 ms step: positions within 1e-8 rad of rtol 1e-12."""
    from scipy.integrate import solve_ivp

    P = flexjoint.PlantParameters()
    plant = open_fmu("FlexJointPlant")
    h, hold, n = 1e-3, 50, 20000
    inputs = np.random.default_rng(1).uniform(-1.5, 1.5, size=(n // hold, 2))  # beyond i_max: clipping too
    got = []
    for k in range(n):
        plant.set(["i_m1", "i_m2"], inputs[k // hold])
        plant.step(k * h, h)
        got.append(plant.get(Q))
    x, ref = np.zeros(8), []
    for u in inputs:
        tau = flexjoint.motor_torque(P, *u)
        sol = solve_ivp(lambda t, z: flexjoint.derivatives(P, z, tau), (0, hold * h), x, method="DOP853",
                        rtol=1e-12, atol=1e-14, t_eval=np.arange(1, hold + 1) * h)
        ref.append(sol.y[:4].T)
        x = sol.y[:, -1]
    error = np.abs(np.array(got) - np.vstack(ref)).max()
    print(f"max |q_FMU - q_ref| over 20 s at 1 ms: {error:.3e} rad")
    assert error <= 1e-8


def test_plant_takes_any_step_up_to_one_second(open_fmu):
    """Variable and 1 s steps with a constant input land on the same trajectory."""
    from scipy.integrate import solve_ivp

    P = flexjoint.PlantParameters()
    tau = flexjoint.motor_torque(P, 0.9, -0.7)
    rng = np.random.default_rng(2)
    grids = [np.arange(0.0, 20.01, 1.0), np.concatenate([[0.0], np.cumsum(rng.uniform(1e-4, 0.4, 200))])]
    for grid in grids:
        grid = grid[grid <= 20.0]
        plant = open_fmu("FlexJointPlant")
        plant.set(["i_m1", "i_m2"], [0.9, -0.7])
        got = []
        for t0, t1 in zip(grid[:-1], grid[1:]):
            plant.step(t0, t1 - t0)
            got.append(plant.get(Q))
        sol = solve_ivp(lambda t, z: flexjoint.derivatives(P, z, tau), (0, grid[-1]), np.zeros(8),
                        method="DOP853", rtol=1e-12, atol=1e-14, t_eval=grid[1:])
        assert np.abs(np.array(got) - sol.y[:4].T).max() <= 1e-8


@pytest.mark.parametrize("model", ["PiPbc", "SatPbc", "SatIntPbc"])
def test_fmu_state_restores_everything(open_fmu, model):
    """Save, run, restore, rerun: identical trajectories of plant and controller."""
    plant = open_fmu("FlexJointPlant")
    params = {} if model == "PiPbc" else {"observer_method": "euler"}
    ctrl = open_fmu(model, parameters=params)
    inputs = list(LAWS[model].INPUTS)
    closed_loop(plant, ctrl, inputs, 100, 0.01)
    saved = plant.get_state(), ctrl.get_state()
    first = closed_loop(plant, ctrl, inputs, 100, 0.01)
    plant.set_state(saved[0])
    ctrl.set_state(saved[1])
    second = closed_loop(plant, ctrl, inputs, 100, 0.01)
    assert np.abs(first).max() > 0.01
    assert np.array_equal(first, second)


def test_serialized_state_round_trips(open_fmu):
    ctrl = open_fmu("SatIntPbc")
    ctrl.set(["q_l1", "q_m2"], [0.3, -0.2])
    for k in range(10):
        ctrl.step(0.01 * k, 0.01)
    slave = ctrl.slave
    blob = slave.serializeFMUState(ctrl.get_state())
    states = ctrl.get(list(sat_int_pbc.STATES))
    for k in range(10):
        ctrl.step(0.1 + 0.01 * k, 0.01)
    assert ctrl.get(list(sat_int_pbc.STATES)) != states
    ctrl.set_state(slave.deserializeFMUState(blob))
    assert ctrl.get(list(sat_int_pbc.STATES)) == states


def test_several_instances_run_side_by_side(open_fmu):
    """Three plants and all three controllers in one process, each an independent loop."""
    results = []
    for model, params in [("SatPbc", {}), ("SatPbc", {"alpha_l1": 0.2, "alpha_m1": 1.0}), ("SatIntPbc", {}),
                          ("PiPbc", {})]:
        plant = open_fmu("FlexJointPlant")
        ctrl = open_fmu(model, parameters=params)
        results.append(closed_loop(plant, ctrl, list(LAWS[model].INPUTS), 200, 0.01)[:, :4])
    solo_plant, solo_ctrl = open_fmu("FlexJointPlant"), open_fmu("SatPbc")
    solo = closed_loop(solo_plant, solo_ctrl, list(sat_pbc.INPUTS), 200, 0.01)[:, :4]
    assert np.array_equal(results[0], solo)
    assert not np.allclose(results[0], results[1])


def test_saturation_holds_under_an_unstable_discretisation(open_fmu):
    """Euler at 50 ms is unstable for C1 (h R_cm (alpha_m beta_m + K_c) = 6.75 > 2): states blow up,
    the command stays within alpha_l + alpha_m."""
    plant = open_fmu("FlexJointPlant")
    ctrl = open_fmu("SatPbc", parameters={"observer_method": "euler"})
    rows = closed_loop(plant, ctrl, list(sat_pbc.INPUTS), 400, 0.05)
    n = len(PLANT_OUT)
    x_cm, u = rows[:, n + 4:n + 6], rows[:, n:n + 2]
    assert np.nanmax(np.abs(x_cm)) > 1e6
    assert np.all(np.abs(u) <= 1.2)
    ctrl.set(["q_l1"], [math.nan])
    assert all(abs(v) <= 1.2 for v in ctrl.get(["i_m1", "i_m2"]))


@pytest.mark.parametrize("model, params, message", [
    ("FlexJointPlant", {"a1": 0.01}, "a1\\*a2"),
    ("SatPbc", {"beta_m1": 0.0}, "beta_m1"),
    ("SatIntPbc", {"observer_method": "trapezoid"}, "observer_method"),
    ("FlexJointPlant", {"rtol": -1.0}, "rtol"),
])
def test_bad_parameters_fail_initialisation_with_their_name(fmu_paths, model, params, message):
    """The FMU logs an fmi2Error naming the parameter, exitInitializationMode returns fmi2Error, and every
    doStep is refused (fmi2Error; fmi2Discard before the loader)."""
    with FmuInstance(fmu_paths[model], "bad") as inst:
        with pytest.raises(FmuError, match=f"initialisation failed: .*{message}"):
            inst.initialize(params)
        with pytest.raises(FmuError, match=f"doStep .*failed.*status 3 \\(error\\).*refused.*{message}"):
            inst.step(0.0, 1e-3)


def test_unknown_parameter_names_close_matches(fmu_paths):
    with FmuInstance(fmu_paths["SatPbc"], "typo") as inst:
        with pytest.raises(FmuError, match="did you mean .*alpha_l1"):
            inst.initialize({"alpha_11": 0.5})
