"""The N-FMU master (:mod:`orchestrator.cosim.master`), pinned row by row against its module docstring.

Systems of a plant, an Encoder and a controller (as ``scenarios/enc_c1.toml``) and loops of two
encoders. Expectations come from the equations (``sat_pbc.control``, ``encoder.quantise``), from
other runs of the master, or from FMUs stepped here by hand; nothing is a stored number.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from conftest import resolved_scenario, scenario
from fmus.controller import sat_pbc
from fmus.plant import flexjoint
from fmus.sensor import encoder
from orchestrator.cosim import results
from orchestrator.cosim.instance import FmuInstance
from orchestrator.cosim.scenario import ScenarioError, validate

CHANNELS = list(encoder.CHANNELS)  # q_l1, q_l2, q_m1, q_m2
Q = [f"plant.{c}" for c in CHANNELS]
PLANT_Y = CHANNELS + [f"d{c}" for c in CHANNELS]  # the plant's angles and rates
MEASURED = [f"encoder.{c}" for c in CHANNELS]
TRUE_IN = [f"encoder.{c}_true" for c in CHANNELS]  # the encoder's inputs
CTRL_IN = [f"controller.{c}" for c in CHANNELS]  # the controller's inputs
XC = ["controller.x_cl1", "controller.x_cl2", "controller.x_cm1", "controller.x_cm2"]
U = ["controller.i_m1", "controller.i_m2"]
APPLIED = ["plant.i_m1", "plant.i_m2"]  # the plant's inputs: the commands it was given
COMMANDS = ["i_m1", "i_m2"]
COUNTS = 4096.0
COUNT = 2 * math.pi / COUNTS
# a start that is no whole number of counts: the encoder must count from it, not from 0
START = {"q_l1_0": 0.3, "q_l2_0": -0.2, "q_m1_0": 0.31, "q_m2_0": -0.21}
ENC_C1 = Path(__file__).resolve().parent.parent / "scenarios" / "enc_c1.toml"
EVERYTHING = ["plant", "encoder", "controller"] + APPLIED + TRUE_IN + CTRL_IN


def system(counts=COUNTS, h_c=0.001, h_p=0.001, h_e=None, stop=0.2, start=START, record=None, **master):
    """plant -> encoder -> controller (SatPbc, defaults) -> plant, wired as scenarios/enc_c1.toml."""
    raw = {"name": "sys", "stop_time": stop,
           "plant": {"fmu": "FlexJointPlant", "step": h_p, "parameters": dict(start or {})},
           "encoder": {"fmu": "Encoder", "step": h_e or h_p,
                       "parameters": {f"counts_{c}": counts for c in CHANNELS}},
           "controller": {"fmu": "SatPbc", "step": h_c},
           "connections": [f"plant.{c} -> encoder.{c}_true" for c in CHANNELS]
           + ["encoder -> controller", "controller -> plant"],
           "master": master}
    if record is not None:
        raw["record"] = record
    return raw


def law(raw):
    """The controller's sat_pbc.Parameters as the scenario resolves them."""
    return resolved_scenario(raw).law_parameters


def cols(table, names):
    return table[names].to_numpy()


def latest(j, n):
    """The latest row <= j at which a component of n base steps communicates."""
    return n * (j // n)


def quantised(q, q_start):
    return [encoder.quantise(float(a), float(s), COUNTS) for a, s in zip(q, q_start)]


def control(P, x_c, y):
    return list(sat_pbc.control(P, [float(v) for v in x_c], [float(v) for v in y]))


# --- 1. an ideal encoder changes nothing -----------------------------------------------------------

TIMED = {"computation_delay": 0.25, "jitter": 0.2, "drop_probability": 0.2, "seed": 5}


@pytest.mark.parametrize("controller, h_c, h_p, h_e, timing", [
    ("SatPbc", 0.001, 0.001, None, None),
    ("SatPbc", 0.005, 0.001, None, None),   # multi-rate, the encoder at the plant's step
    ("SatPbc", 0.005, 0.001, 0.005, None),  # multi-rate, the encoder at the controller's step
    ("SatIntPbc", 0.004, 0.001, None, None),
    ("SatPbc", 0.002, 0.001, None, TIMED),  # a real digital controller: upstream through the encoder
])
def test_an_ideal_encoder_between_plant_and_controller_changes_nothing_bit_for_bit(cosim, controller, h_c, h_p,
                                                                                     h_e, timing):
    two = scenario(controller, h_c=h_c, h_p=h_p, stop=0.3)
    three = system(0.0, h_c=h_c, h_p=h_p, h_e=h_e, stop=0.3, start=None)
    three["controller"]["fmu"] = controller
    if timing:
        two["controller"]["timing"] = three["controller"]["timing"] = timing
    a, b = cosim(two), cosim(three)
    assert not a.diverged and not b.diverged
    plant = 1 + len(flexjoint.OUTPUTS)  # time and the plant's outputs, then the encoder's (scenario order)
    assert list(b.table.columns) == list(a.table.columns[:plant]) + MEASURED + list(a.table.columns[plant:])
    for column in a.table.columns:  # every plant and controller column, and time
        assert np.array_equal(a.table[column].to_numpy(), b.table[column].to_numpy()), column
    assert a.info["timing"] == b.info["timing"]
    assert b.info["order"] == ["encoder", "controller", "plant"]


def test_a_4096_count_encoder_does_change_the_trajectory(cosim):
    """The comparison above can fail: quantisation moves the plant."""
    two = cosim(scenario(h_c=0.001, stop=0.3)).table
    three = cosim(system(COUNTS, stop=0.3, start=None)).table
    assert not np.array_equal(cols(two, Q), cols(three, Q))


# --- 2. the order of the scenario does not matter --------------------------------------------------

def enc_c1(stop=0.2):
    raw = tomllib.loads(ENC_C1.read_text())
    raw["stop_time"] = stop
    return raw


def reordered(raw, names, connections):
    """``raw`` with its components (and every other key) in the order ``names``, connections replaced."""
    out = {k: v for k, v in raw.items() if k not in names and k != "connections"}
    out.update({n: raw[n] for n in names})
    out["connections"] = connections
    return out


def test_the_order_of_components_and_connections_does_not_change_the_results(cosim):
    raw = enc_c1()
    base = cosim(raw)
    assert list(base.info["components"]) == ["plant", "encoder", "controller"]  # as written in the file
    assert base.info["order"] == ["encoder", "controller", "plant"]  # topological, not as written
    wires = raw["connections"]
    variants = [reordered(raw, ["controller", "encoder", "plant"], wires[::-1]),
                reordered(raw, ["encoder", "plant", "controller"], wires[3:] + wires[:3]),
                reordered(raw, ["controller", "plant", "encoder"], [wires[4], wires[0], wires[5]] + wires[1:4])]
    columns = list(base.table.columns)
    for variant in variants:
        res = cosim(variant)
        assert list(res.info["components"]) != ["plant", "encoder", "controller"]
        assert res.info["order"] == ["encoder", "controller", "plant"]
        assert sorted(res.table.columns) == sorted(columns)
        assert res.table[columns].equals(base.table)
        fixed = cosim(dict(variant, record=["plant", "encoder", "controller"]))  # the same record: the same table
        assert fixed.table.equals(base.table)


def test_the_order_follows_feedthrough_not_names(cosim):
    """A sensor named to sort last still comes first: its outputs feed the controller at once."""
    raw = enc_c1()
    renamed = {("z_sensor" if k == "encoder" else k): v for k, v in raw.items()}
    renamed["connections"] = [c.replace("encoder", "z_sensor") for c in raw["connections"]]
    res = cosim(renamed)
    assert res.info["order"] == ["z_sensor", "controller", "plant"]
    base = cosim(raw).table
    assert res.table.rename(columns=lambda c: c.replace("z_sensor.", "encoder."))[list(base.columns)].equals(base)


# --- 3. gauss-seidel rows with a 4096-count encoder ------------------------------------------------

@pytest.mark.parametrize("n_e, n_c", [(1, 1), (1, 2), (2, 2)])
def test_gauss_seidel_rows_follow_the_encoder_and_the_control_law(cosim, n_e, n_c):
    """At t_j: encoder = quantised plant angles at its latest point; u = control(x_c, encoder) there."""
    h = 0.001
    raw = system(h_c=n_c * h, h_e=n_e * h, stop=0.2, record=EVERYTHING)
    P = law(raw)
    t = cosim(raw).table
    q, y, x_c, u = cols(t, Q), cols(t, MEASURED), cols(t, XC), cols(t, U)
    applied, true_in, ctrl_in = cols(t, APPLIED), cols(t, TRUE_IN), cols(t, CTRL_IN)
    q0 = list(q[0])
    assert q0 == [START[f"{c}_0"] for c in CHANNELS]
    for j in range(len(t)):
        e, c = latest(j, n_e), latest(j, n_c)
        assert list(true_in[j]) == list(q[e])  # the encoder's inputs: the plant at its latest point
        assert list(y[j]) == quantised(q[e], q0)  # floor rule, counted from the start angles
        assert list(ctrl_in[j]) == list(y[c])  # the controller's inputs: the encoder at the same instant
        assert list(u[j]) == control(P, x_c[c], y[c])  # ... and its command from them at once
        assert list(applied[j]) == list(u[j])  # the plant gets it at once
    counts = (y - q[0]) / COUNT
    assert np.allclose(counts, np.round(counts), rtol=0, atol=1e-6)  # whole counts from the start
    held = q[[latest(j, n_e) for j in range(len(t))]]
    assert np.any(y != held) and np.all(y <= held) and np.all(held - y < COUNT)  # rounded down, by < a count


# --- 4. jacobi with three FMUs --------------------------------------------------------------------

@pytest.mark.parametrize("n_c", [1, 2])
def test_jacobi_gives_each_component_what_the_others_had_before_the_exchange(cosim, n_c):
    """Encoder at t_j: its input of t_{j-1}; u at t_k: the encoder's output at the controller's previous point."""
    raw = system(h_c=n_c * 0.001, stop=0.2, algorithm="jacobi", record=EVERYTHING)
    P = law(raw)
    res = cosim(raw)
    t = res.table
    assert res.info["order"] == ["encoder", "controller", "plant"]
    q, y, x_c, u = cols(t, Q), cols(t, MEASURED), cols(t, XC), cols(t, U)
    applied, true_in, ctrl_in = cols(t, APPLIED), cols(t, TRUE_IN), cols(t, CTRL_IN)
    q0 = list(q[0])
    # t0: the initial exchange in the Gauss-Seidel order; the encoder counts 0 before its first step
    assert list(y[0]) == q0 and list(u[0]) == control(P, x_c[0], y[0])
    for j in range(1, len(t)):
        assert list(y[j]) == quantised(q[j - 1], q0)
        c = latest(j, n_c)
        if c >= n_c:
            assert list(u[j]) == control(P, x_c[c], y[c - n_c])
    for j in range(len(t)):  # the inputs are set from the values read at this exchange
        c = latest(j, n_c)
        assert list(true_in[j]) == list(q[j])
        assert list(ctrl_in[j]) == list(y[c])
        assert list(applied[j]) == list(u[j])
    gauss_seidel = cosim(system(h_c=n_c * 0.001, stop=0.2)).table
    assert not np.array_equal(cols(gauss_seidel, U), u)


# --- 5. a delay on one connection -----------------------------------------------------------------

def test_a_delay_on_one_connection_delays_that_input_alone(cosim):
    """i_m1 two controller steps late (the initial exchange's value before), i_m2 at once."""
    raw = system(h_c=0.002, stop=0.1, record=["plant", "controller"] + APPLIED)
    raw["connections"] = raw["connections"][:-1] + [
        {"from": "controller.i_m1", "to": "plant.i_m1", "delay_steps": 2}, "controller.i_m2 -> plant.i_m2"]
    P = law(raw)
    res = cosim(raw)
    t = res.table
    assert "controller.i_m1 -> plant.i_m1 (delay_steps = 2)" in res.info["connections"]
    u, applied, x_c, q = cols(t, U), cols(t, APPLIED), cols(t, XC), cols(t, Q)
    initial = control(P, x_c[0], q[0])  # the initial exchange: the encoder counts 0, so it passes q0
    assert list(u[0]) == initial
    for j in range(len(t)):
        k = j // 2  # the controller's latest communication point, at row 2k
        assert applied[j][0] == (u[2 * (k - 2)][0] if k >= 2 else initial[0]), j
        assert applied[j][1] == u[2 * k][1], j
    assert not np.array_equal(applied[:, 0], u[:, 0])
    plain = raw["connections"][:-2] + ["controller -> plant"]
    assert not np.array_equal(cosim(dict(raw, connections=plain)).table[Q].to_numpy(), q)


# --- 6. computation delay -------------------------------------------------------------------------

def test_half_a_step_of_computation_delay_acts_one_plant_step_after_the_sample(cosim):
    """h_c = 2 h_p, d = 0.5: the command of the sample at t_k is the plant's input from t_k + h_p on."""
    raw = system(h_c=0.002, stop=0.1, record=EVERYTHING)
    raw["controller"]["timing"] = {"computation_delay": 0.5}
    P = law(raw)
    res = cosim(raw)
    t = res.table
    timing = res.info["timing"]["controller"]
    samples = 50
    assert timing["sample_times"] == pytest.approx([0.002 * k for k in range(samples)], abs=1e-15)
    assert timing["actuation_times"] == pytest.approx([0.002 * k + 0.001 for k in range(samples)], abs=1e-15)
    assert timing["dropped"] == []
    x_c, y, u, applied = cols(t, XC), cols(t, MEASURED), cols(t, U), cols(t, APPLIED)
    assert list(applied[0]) == control(P, x_c[0], y[0])  # before the first actuation: the initial exchange
    for k in range(samples):
        # the outputs of sample k (state and command) appear at the actuation, row 2k + 1
        command = control(P, x_c[2 * k + 1], y[2 * k])  # computed from the encoder at the sample t_k
        assert list(u[2 * k + 1]) == command
        assert list(applied[2 * k + 1]) == command and list(applied[2 * k + 2]) == command
        if k:
            assert list(applied[2 * k]) == list(applied[2 * k - 1])  # the sample itself changes nothing
            assert list(x_c[2 * k]) == list(x_c[2 * k - 1])


def plant_by_hand(path, parameters, initial, switches, n_steps, h):
    """The plant FMU stepped here: commands switched at instants (j, offset) = t_j + offset, 0 <= offset < h.

    Times come from the indices, t_j = j h, as the master's docstring defines its grid. Returns the
    plant's angles and rates at every t_j.
    """
    plant = FmuInstance(path, "plant_by_hand")
    try:
        plant.initialize(parameters)
        plant.set(COMMANDS, initial)
        rows, at, todo = [plant.get(PLANT_Y)], (0, 0.0), sorted(switches)

        def go(to):
            nonlocal at
            if to != at:
                plant.step(at[0] * h + at[1], (to[0] - at[0]) * h + (to[1] - at[1]))
                at = to

        for j in range(1, n_steps + 1):
            while todo and todo[0][0] < (j, 0.0):
                instant, command = todo.pop(0)
                go(instant)
                plant.set(COMMANDS, command)
            go((j, 0.0))
            rows.append(plant.get(PLANT_Y))
        return np.array(rows)
    finally:
        plant.close()


def test_a_computation_delay_off_the_grid_switches_the_command_between_plant_steps(cosim, fmu_paths):
    """d = 0.3, h_c = 2 h_p: the plant's step is split at t_k + 0.3 h_c, where the new command starts."""
    h, h_c, d, stop = 0.001, 0.002, 0.3, 0.1
    raw = system(h_c=h_c, stop=stop, record=EVERYTHING)
    raw["controller"]["timing"] = {"computation_delay": d}
    P = law(raw)
    res = cosim(raw)
    t = res.table
    x_c, y, u, applied = cols(t, XC), cols(t, MEASURED), cols(t, U), cols(t, APPLIED)
    samples = 50
    assert res.info["timing"]["controller"]["actuation_times"] == pytest.approx(
        [k * h_c + d * h_c for k in range(samples)], abs=1e-15)
    commands = [control(P, x_c[2 * k + 1], y[2 * k]) for k in range(samples)]  # the law at each sample
    assert all(list(u[2 * k + 1]) == commands[k] for k in range(samples))
    initial = list(applied[0])
    assert initial == control(P, x_c[0], y[0])
    plant = resolved_scenario(raw).component("plant").values
    n_steps = int(round(stop / h))
    reference = plant_by_hand(fmu_paths["FlexJointPlant"], plant, initial,
                              [((2 * k, d * h_c), commands[k]) for k in range(samples)], n_steps, h)
    cosimulated = t[[f"plant.{v}" for v in PLANT_Y]].to_numpy()
    assert np.array_equal(reference, cosimulated)
    # the check tells the instants apart: switching on the grid (t_k + h_p) or at the sample is far off
    for offset in ((1, 0.0), (0, 0.0)):
        other = plant_by_hand(fmu_paths["FlexJointPlant"], plant, initial,
                              [((2 * k + offset[0], offset[1]), commands[k]) for k in range(samples)], n_steps, h)
        assert np.abs(other - cosimulated).max() > 1e-4


# --- 7. jitter and drops --------------------------------------------------------------------------

def jittery(seed, stop=0.5, d=0.25, jitter=0.2, p=0.2):
    """Plant and encoder at 1 ms, controller at 2 ms: a_k lies in (t_k, t_k + h_p), before row 2k + 1."""
    raw = system(h_c=0.002, stop=stop, record=["plant", "encoder", "controller"] + APPLIED)
    raw["controller"]["timing"] = {"computation_delay": d, "jitter": jitter, "drop_probability": p, "seed": seed}
    return raw


def test_jitter_and_drops_are_recorded_reproducible_and_within_their_bounds(cosim, tmp_path):
    h_c, d, J, p = 0.002, 0.25, 0.2, 0.2
    res = cosim(jittery(3))
    assert not res.diverged
    timing = res.info["timing"]["controller"]
    meta = json.loads(results.write(res, tmp_path).with_suffix(".json").read_text())
    assert meta["timing"]["controller"] == timing
    assert {"sample_times", "actuation_times", "dropped"} <= set(timing)
    again = cosim(jittery(3))
    assert again.table.equals(res.table) and again.info["timing"]["controller"] == timing
    other = cosim(jittery(4)).info["timing"]["controller"]
    assert other["sample_times"] != timing["sample_times"] and other["dropped"] != timing["dropped"]

    s = np.array(timing["sample_times"])
    n = len(s)
    assert n == 250
    e = (s - h_c * np.arange(n)) / h_c
    assert np.all(e >= -1e-9) and np.all(e < J + 1e-9)  # s_k in [t_k, t_k + J h_c)
    assert abs(e.mean() - J / 2) < 4 * J / math.sqrt(12 * n)  # uniform in [0, J)
    assert e.min() < 0.05 * J and e.max() > 0.95 * J
    assert np.all(np.diff(s) > 0)
    dropped = timing["dropped"]
    assert dropped == sorted(set(dropped)) and all(0 <= k < n for k in dropped)
    assert abs(len(dropped) / n - p) < 4 * math.sqrt(p * (1 - p) / n)
    kept = [k for k in range(n) if k not in dropped]
    a = np.array(timing["actuation_times"])
    assert len(a) == len(kept)
    assert np.allclose(a - s[kept], d * h_c, rtol=0, atol=1e-15)
    assert np.all(a[:-1] < s[kept][1:])  # each command before the next sample: order kept

    t = res.table
    applied, u, x_c = cols(t, APPLIED), cols(t, U), cols(t, XC)
    for k in range(n):  # row 2k + 1 = t_k + h_p comes after a_k; row 2k + 2 = t_{k+1} before a_{k+1}
        assert list(applied[2 * k + 2]) == list(applied[2 * k + 1])
        if k in dropped:  # no outputs: the plant keeps the previous command, the controller its outputs
            assert list(applied[2 * k + 1]) == list(applied[2 * k])
            assert list(u[2 * k + 1]) == list(u[2 * k]) and list(x_c[2 * k + 1]) == list(x_c[2 * k])
        else:
            assert list(applied[2 * k + 1]) == list(u[2 * k + 1])
            assert list(applied[2 * k + 1]) != list(applied[2 * k])  # a new command


def run_by_hand(paths, n_steps, h, h_c, timing, jacobi=False, nominal=False):
    """Plant and SatPbc stepped here from a run's recorded instants (the master's timing section).

    At a kept sample s_k the plant is stepped to s_k, the controller from its last sample to t_k (its
    own clock, over both periods after a drop); its inputs are set from the plant and its outputs read
    (under jacobi: read, then set); at a_k the plant gets them. ``nominal`` samples at t_k instead.
    Returns the plant's angles and rates and the command in force at every t_j.
    """
    plant, ctrl = FmuInstance(paths["FlexJointPlant"], "plant_by_hand"), FmuInstance(paths["SatPbc"], "ctrl_by_hand")
    try:
        plant.initialize({})
        ctrl.initialize({})
        ctrl.set(CHANNELS, plant.get(CHANNELS))  # the initial exchange, controller first
        command = ctrl.get(COMMANDS)
        plant.set(COMMANDS, command)
        events = [(j * h, 2, None) for j in range(n_steps + 1)]
        actuations = iter(timing["actuation_times"])
        for k, s in enumerate(timing["sample_times"]):
            if k not in timing["dropped"]:
                events += [(k * h_c if nominal else s, 0, k), (next(actuations), 1, k)]
        now, ctrl_at, rows = 0.0, 0.0, []
        for when, kind, k in sorted(events, key=lambda e: e[:2]):
            if when > now:
                plant.step(now, when - now)
                now = when
            if kind == 0:
                if k * h_c > ctrl_at:
                    ctrl.step(ctrl_at, k * h_c - ctrl_at)
                    ctrl_at = k * h_c
                if jacobi:
                    pending = ctrl.get(COMMANDS)
                    ctrl.set(CHANNELS, plant.get(CHANNELS))
                else:
                    ctrl.set(CHANNELS, plant.get(CHANNELS))
                    pending = ctrl.get(COMMANDS)
            elif kind == 1:
                command = pending
                plant.set(COMMANDS, command)
            else:
                rows.append(plant.get(PLANT_Y) + list(command))
        return np.array(rows)
    finally:
        plant.close()
        ctrl.close()


@pytest.mark.parametrize("algorithm, timing", [
    ("gauss-seidel", dict(computation_delay=0.25, jitter=0.2, drop_probability=0.2, seed=2)),
    ("gauss-seidel", dict(jitter=0.5, drop_probability=0.1, seed=7)),
    ("jacobi", dict(computation_delay=0.25, jitter=0.2, drop_probability=0.2, seed=2)),
    ("jacobi", dict(jitter=0.5, seed=7)),
])
def test_jitter_and_drops_match_the_fmus_stepped_by_hand(cosim, fmu_paths, algorithm, timing):
    h, h_c, stop = 0.001, 0.002, 0.2
    raw = scenario(h_c=h_c, h_p=h, stop=stop, algorithm=algorithm)
    raw["controller"]["timing"] = timing
    raw["record"] = ["plant", "controller"] + APPLIED
    res = cosim(raw)
    recorded = res.info["timing"]["controller"]
    got = res.table[[f"plant.{v}" for v in PLANT_Y] + APPLIED].to_numpy()
    n_steps = int(round(stop / h))
    expected = run_by_hand(fmu_paths, n_steps, h, h_c, recorded, jacobi=algorithm == "jacobi")
    # the master computes its instants from indices, this from the recorded times: a few ulps apart
    assert np.abs(expected - got).max() < 1e-12
    assert np.abs(cols(res.table, U) - got[:, -2:]).max() < 1e-12  # the command in force is the published one
    nominal = run_by_hand(fmu_paths, n_steps, h, h_c, recorded, jacobi=algorithm == "jacobi", nominal=True)
    assert np.abs(nominal - got).max() > 1e-5  # sampling at t_k instead of s_k is told apart


# --- 8. what is refused ---------------------------------------------------------------------------

def without(raw, *connections):
    return [c for c in raw["connections"] if c not in connections]


BASE = system(stop=0.01)
BY_NAME = [f"encoder.{c} -> controller.{c}" for c in CHANNELS]


@pytest.mark.parametrize("connections, problem", [
    (BASE["connections"] + ["plant.q_l2 -> encoder.q_l1_true"],
     "test.toml: encoder input 'q_l1_true' is connected 2 times"),
    (BASE["connections"] + ["encoder.q_m1 -> controller.q_m1"],  # once by name, once by itself
     "test.toml: controller input 'q_m1' is connected 2 times"),
    (without(BASE, "plant.q_l2 -> encoder.q_l2_true"), "test.toml: encoder input 'q_l2_true' is not connected"),
    (without(BASE, "encoder -> controller") + BY_NAME[1:] + ["plant.tau_1 -> controller.q_l1"],
     "test.toml: connections[{last}]: plant.tau_1 -> controller.q_l1: the units differ, 'N.m' and 'rad'"),
])
def test_bad_wiring_is_refused_naming_the_input(cosim, connections, problem):
    """A connection's problem names its place in the list, ``{last}`` here."""
    with pytest.raises(ScenarioError) as refused:
        cosim(dict(BASE, connections=connections))
    assert refused.value.problems == [problem.format(last=len(connections) - 1)]


def test_a_record_of_a_variable_that_does_not_exist_is_refused(cosim):
    with pytest.raises(ScenarioError) as refused:
        cosim(dict(BASE, record=["plant", "encoder.q_l1_true", "plant.q_l9"]))
    assert refused.value.problems == ["test.toml: record[2]: plant.q_l9: FlexJointPlant.fmu has no output or "
                                      "input of that name"]
    with pytest.raises(ScenarioError, match=r"record\[0\]: no component 'sensor' \(did you mean 'encoder'\?\)"):
        cosim(dict(BASE, record=["sensor.q_l1"]))


@pytest.mark.parametrize("timing, key, bound", [
    ({"computation_delay": 1.0}, "computation_delay", "< 1"),
    ({"computation_delay": 0.5, "jitter": 0.5}, "jitter", "< 0.5"),
    ({"computation_delay": 0.6, "jitter": 0.5}, "jitter", "< 0.4"),
    ({"jitter": 1.0}, "jitter", "< 1"),
    ({"computation_delay": 0.9, "jitter": 0.1}, "jitter", "< 0.1"),
    ({"computation_delay": 0.7, "jitter": 0.3}, "jitter", "< 0.3"),  # 1 - 0.7 rounds above 0.3: the sum is checked
])
def test_timing_that_would_reorder_samples_and_commands_is_refused_naming_the_key(timing, key, bound):
    raw = system(stop=0.01)
    raw["controller"]["timing"] = timing
    with pytest.raises(ScenarioError) as refused:
        validate(raw, "test.toml")
    [problem] = refused.value.problems
    assert problem.startswith(f"test.toml: controller.timing.{key}: must be >= 0 and {bound} "), problem


# --- algebraic loops: two encoders feeding each other ----------------------------------------------

OFFSET_A, OFFSET_B = 2.0**-10, 2.0**-11  # dyadic: every sum below is exact


def encoder_loop(algorithm="gauss-seidel", delay=None):
    """enc_a -> enc_b -> enc_a, channel by channel; ideal but for an offset, so each adds it to its input."""
    ideal = {f"counts_{c}": 0.0 for c in CHANNELS}
    back = [{"from": f"enc_b.{c}", "to": f"enc_a.{c}_true"} for c in CHANNELS]
    if delay is not None:
        for connection in back:
            connection["delay_steps"] = delay
    return {"name": "loop", "stop_time": 0.02, "master": {"algorithm": algorithm},
            "enc_a": {"fmu": "Encoder", "step": 0.001,
                      "parameters": dict(ideal, **{f"offset_{c}": OFFSET_A for c in CHANNELS})},
            "enc_b": {"fmu": "Encoder", "step": 0.001,
                      "parameters": dict(ideal, **{f"offset_{c}": OFFSET_B for c in CHANNELS})},
            "connections": [f"enc_a.{c} -> enc_b.{c}_true" for c in CHANNELS] + back,
            "record": ["enc_a", "enc_b"] + [f"enc_a.{c}_true" for c in CHANNELS]}


LOOP_MESSAGE = ("test.toml: connections: algebraic loop enc_a -> enc_b -> enc_a: each of these components has an "
                "output that depends directly on its inputs and feeds the next without a delay; give one "
                "connection in the loop delay_steps >= 1, or use master.algorithm = \"jacobi\"")


def test_an_algebraic_loop_is_refused_under_gauss_seidel_naming_the_cycle(cosim):
    with pytest.raises(ScenarioError) as refused:
        cosim(encoder_loop())
    assert refused.value.problems == [LOOP_MESSAGE]
    with pytest.raises(ScenarioError) as refused:  # a delay of 0 breaks nothing
        cosim(encoder_loop(delay=0))
    assert refused.value.problems == [LOOP_MESSAGE]


def loop_columns(t):
    a = cols(t, [f"enc_a.{c}" for c in CHANNELS])
    b = cols(t, [f"enc_b.{c}" for c in CHANNELS])
    return a, b, cols(t, [f"enc_a.{c}_true" for c in CHANNELS])


def test_a_delay_on_the_connections_back_breaks_the_loop(cosim):
    """Gauss-seidel, enc_b -> enc_a one step late: a_k = b_{k-1} + o_a, then b_k = a_k + o_b."""
    res = cosim(encoder_loop(delay=1))
    assert res.info["order"] == ["enc_a", "enc_b"]
    a, b, a_in = loop_columns(res.table)
    for k in range(1, len(a)):
        assert list(a_in[k]) == list(b[k - 1])
        assert list(a[k]) == list(b[k - 1] + OFFSET_A)
        assert list(b[k]) == list(a[k] + OFFSET_B)
    assert np.all(np.diff(b[:, 0]) == OFFSET_A + OFFSET_B)


def test_jacobi_runs_the_loop_with_one_step_of_lag_per_component(cosim):
    """Jacobi: a_k = b_{k-1} + o_a and b_k = a_{k-1} + o_b; the inputs set at t_k are the values read there."""
    res = cosim(encoder_loop("jacobi"))
    assert res.info["order"] == ["enc_a", "enc_b"]  # the names on a cycle, alphabetically
    a, b, a_in = loop_columns(res.table)
    for k in range(1, len(a)):
        assert list(a[k]) == list(b[k - 1] + OFFSET_A)
        assert list(b[k]) == list(a[k - 1] + OFFSET_B)
    assert np.array_equal(a_in, b)


def test_one_delayed_connection_breaks_a_loop_inside_a_larger_system(cosim):
    """plant -> enc_a -> enc_b -> controller -> plant, and enc_b.q_l1 closes a loop back to enc_a."""
    ideal = {f"counts_{c}": 0.0 for c in CHANNELS}
    raw = {"name": "loop4", "stop_time": 0.05,
           "plant": {"fmu": "FlexJointPlant", "step": 0.001},
           "enc_a": {"fmu": "Encoder", "step": 0.001, "parameters": dict(ideal, offset_q_l1=OFFSET_A)},
           "enc_b": {"fmu": "Encoder", "step": 0.001, "parameters": dict(ideal, offset_q_l1=OFFSET_B)},
           "controller": {"fmu": "SatPbc", "step": 0.001},
           "connections": [f"plant.{c} -> enc_a.{c}_true" for c in CHANNELS[1:]]
           + [f"enc_a.{c} -> enc_b.{c}_true" for c in CHANNELS]
           + ["enc_b -> controller", "controller -> plant", "enc_b.q_l1 -> enc_a.q_l1_true"]}
    with pytest.raises(ScenarioError) as refused:
        cosim(raw)
    assert refused.value.problems == [LOOP_MESSAGE]
    raw["connections"][-1] = {"from": "enc_b.q_l1", "to": "enc_a.q_l1_true", "delay_steps": 1}
    res = cosim(raw)
    assert not res.diverged and res.info["order"] == ["enc_a", "enc_b", "controller", "plant"]
    b = res.table["enc_b.q_l1"].to_numpy()
    assert np.all(np.diff(b) == OFFSET_A + OFFSET_B)


# --- delays across off-grid exchanges ---------------------------------------------------

def test_a_measurement_delay_with_a_computation_delay_feeds_the_plant_of_one_step_before(cosim):
    """plant.q -> controller one plant step late, d = 0.3: the sample at t_k takes q(t_{k-1})."""
    raw = scenario(h_c=0.002, h_p=0.002, stop=0.02)
    raw["connections"] = [{"from": f"plant.{c}", "to": f"controller.{c}", "delay_steps": 1} for c in CHANNELS] \
        + ["controller -> plant"]
    raw["record"] = ["plant"] + CTRL_IN
    ideal = cosim(raw).table  # without timing the delay holds, which shows what it means
    assert np.array_equal(cols(ideal, CTRL_IN)[1:], cols(ideal, Q)[:-1])
    raw["controller"]["timing"] = {"computation_delay": 0.3}
    t = cosim(raw).table
    # a timed controller samples at its instants before the stop time only: the last row holds the last sample
    assert np.array_equal(cols(t, CTRL_IN)[1:-1], cols(t, Q)[:-2])
    assert np.array_equal(cols(t, CTRL_IN)[-1], cols(t, CTRL_IN)[-2])


def test_a_delayed_sensor_input_upstream_of_a_jittered_controller_keeps_the_plant_of_one_step_before(cosim):
    """plant.q -> encoder one plant step late, controller with jitter: encoder input at t_j is q(t_{j-1})."""
    raw = system(0.0, h_c=0.002, stop=0.02, record=["plant"] + TRUE_IN)
    raw["connections"] = [{"from": f"plant.{c}", "to": f"encoder.{c}_true", "delay_steps": 1} for c in CHANNELS] \
        + ["encoder -> controller", "controller -> plant"]
    raw["controller"]["timing"] = {"jitter": 0.5, "seed": 1}
    t = cosim(raw).table
    assert np.array_equal(cols(t, TRUE_IN)[1:], cols(t, Q)[:-1])
