"""The Encoder FMU (issue 9): rounding, start position, noise, its generator in the FMU state, bad parameters."""
import json
import math
import random
import struct

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from conftest import resolved_scenario, scenario
from fmus.sensor import encoder
from fmus.signals import names
from orchestrator.cosim.instance import FmuError, FmuInstance
from orchestrator.cosim.scenario import ScenarioError

TRUE, MEASURED = list(names(encoder.INPUTS)), list(names(encoder.OUTPUTS))
STEP = 2 * math.pi / 4096
IDEAL = {name: 0.0 for name in encoder.COUNTS}


@pytest.fixture
def open_encoder(fmu_paths):
    opened = []

    def _open(parameters=None, initialize=True):
        inst = FmuInstance(fmu_paths["Encoder"], f"encoder{len(opened)}")
        opened.append(inst)
        if initialize:
            inst.initialize(parameters)
        return inst

    yield _open
    for inst in opened:
        inst.close()


def trajectory(inst, steps, t0=0.0, h=0.01):
    """Step, then read every output, ``steps`` times; the inputs stay as they are."""
    rows = []
    for k in range(steps):
        inst.step(t0 + k * h, h)
        rows.append(inst.get(MEASURED))
    return np.array(rows)


def test_the_count_is_the_floor_relative_to_the_start_on_both_sides():
    for q_start in (0.0, 0.3, -1.7):
        assert encoder.quantise(q_start + 0.5 * STEP, q_start, 4096.0) == q_start
        assert encoder.quantise(q_start - 0.5 * STEP, q_start, 4096.0) == q_start - STEP  # floor, not towards 0
        assert encoder.quantise(q_start + 2.999 * STEP, q_start, 4096.0) == q_start + 2 * STEP
        assert encoder.quantise(q_start - 2.001 * STEP, q_start, 4096.0) == q_start - 3 * STEP
        for k in range(-20000, 20001, 7):  # an angle on a boundary reads itself, although the division may round
            assert encoder.quantise(q_start + k * STEP, q_start, 4096.0) == q_start + k * STEP
    assert encoder.quantise(0.1, 0.0, 1.0) == 0.0 and encoder.quantise(-0.1, 0.0, 1.0) == -2 * math.pi
    assert encoder.quantise(0.1234, 0.5, 0.0) == 0.1234  # 0 counts: no rounding
    assert math.isnan(encoder.quantise(math.nan, 0.0, 4096.0)) and encoder.quantise(math.inf, 0.0, 4096.0) == math.inf


def test_a_reading_is_never_above_the_angle_and_less_than_a_count_below():
    rng = random.Random(5)
    for _ in range(20000):
        q_start, q, counts = rng.uniform(-3, 3), rng.uniform(-30, 30), rng.choice([1.0, 3.0, 4096.0, 1e6, 2.0**31])
        y = encoder.quantise(q, q_start, counts)
        assert y <= q < y + 2 * math.pi / counts * (1 + 1e-9)
        count = (y - q_start) / (2 * math.pi / counts)
        assert abs(count - round(count)) < 1e-6 + 1e-12 * abs(count)  # a whole number of counts


def test_the_fmu_counts_from_the_input_over_its_first_step(open_encoder):
    enc = open_encoder()
    enc.set(TRUE, [0.4, -0.3, 1.0, 2.0])
    assert enc.get(MEASURED) == [0.4, -0.3, 1.0, 2.0]  # before the first step: count 0 at whatever the input is
    enc.set(TRUE, [0.41, -0.3, 1.0, 2.0])
    assert enc.get(MEASURED)[0] == 0.41  # still following the input
    enc.step(0.0, 0.01)  # counts from q_start = the input held over this step
    enc.set(TRUE, [0.41 + 2.5 * STEP, -0.3 - 0.25 * STEP, 1.0 + 3 * STEP, 2.0])
    assert enc.get(MEASURED) == [0.41 + 2 * STEP, -0.3 - STEP, 1.0 + 3 * STEP, 2.0]
    enc.step(0.01, 0.01)
    assert enc.get(MEASURED) == [0.41 + 2 * STEP, -0.3 - STEP, 1.0 + 3 * STEP, 2.0]  # the start stays


def test_the_offset_is_added_after_rounding(open_encoder):
    enc = open_encoder({"offset_q_l2": 0.01, "counts_q_m1": 8.0})
    enc.set(TRUE, [0.0, 0.0, 0.0, 0.0])
    enc.step(0.0, 0.01)
    enc.set(TRUE, [0.3, 0.3, 0.9, 0.3])
    assert enc.get(MEASURED) == [0.3 // STEP * STEP, 0.3 // STEP * STEP + 0.01, math.pi / 4, 0.3 // STEP * STEP]


def _bits(values):
    return [struct.pack("<d", v) for v in values]


def test_ideal_channels_pass_their_inputs_through_bit_for_bit(open_encoder):
    enc = open_encoder({**IDEAL, "seed": 7.0})
    values = [-0.0, 5e-324, -1e300, math.inf, -math.inf, math.nan, 0.1 + 0.2, -math.pi]
    values += [random.Random(1).uniform(-10, 10) for _ in range(40)]
    for k in range(0, len(values), 4):
        enc.set(TRUE, values[k:k + 4])
        assert _bits(enc.get(MEASURED)) == _bits(values[k:k + 4])
        enc.step(0.01 * k, 0.01)
        assert _bits(enc.get(MEASURED)) == _bits(values[k:k + 4])


def test_noise_is_gaussian_with_its_standard_deviation_and_independent_per_channel(open_encoder):
    stds = [0.01, 0.002, 0.0, 0.05]
    enc = open_encoder({**IDEAL, **dict(zip(encoder.NOISE_STDS, stds)), "seed": 11.0})
    q = [0.5, -0.2, 1.5, 3.0]
    enc.set(TRUE, q)
    n = 20000
    errors = trajectory(enc, n, h=0.001) - np.array(q)
    assert np.all(errors[:, 2] == 0.0)  # a channel without noise stays exact
    for j in (0, 1, 3):
        assert abs(errors[:, j].mean()) < 4 * stds[j] / math.sqrt(n)
        assert errors[:, j].std() == pytest.approx(stds[j], rel=0.03)
    correlation = np.corrcoef(errors[:, [0, 1, 3]].T)
    assert np.abs(correlation - np.eye(3)).max() < 0.04
    assert np.abs(np.corrcoef(errors[1:, 0], errors[:-1, 0])[0, 1]) < 0.04  # independent in time


def test_noise_is_drawn_once_per_step_not_per_read(open_encoder):
    enc = open_encoder({"noise_std_q_l1": 0.1, "counts_q_l1": 0.0})
    enc.set(TRUE, [1.0, 0.0, 0.0, 0.0])
    first = enc.get(MEASURED)
    assert enc.get(MEASURED) == first and first[0] != 1.0  # n_0: drawn at exitInitializationMode
    enc.set(TRUE, [2.0, 0.0, 0.0, 0.0])
    assert enc.get(["q_l1"])[0] - 2.0 == pytest.approx(first[0] - 1.0, abs=1e-15)  # same n_0, new input
    enc.step(0.0, 0.01)
    after = enc.get(MEASURED)
    assert enc.get(MEASURED) == after
    assert after[0] - 2.0 != first[0] - 1.0  # n_1, drawn by the step


def test_the_samples_follow_random_random_of_the_seed(open_encoder):
    enc = open_encoder({**IDEAL, **{name: 1.0 for name in encoder.NOISE_STDS}, "seed": 42.0})
    enc.set(TRUE, [0.0] * 4)
    got = [enc.get(MEASURED)] + trajectory(enc, 5).tolist()
    rng = random.Random(42)
    assert got == [[rng.gauss(0.0, 1.0) for _ in range(4)] for _ in range(6)]


def test_the_same_seed_gives_the_same_trajectory_and_another_seed_another(open_encoder):
    def run(seed):
        enc = open_encoder({"noise_std_q_l1": 0.01, "noise_std_q_m2": 0.001, "seed": seed})
        enc.set(TRUE, [0.3, 0.1, -0.2, 0.7])
        return trajectory(enc, 200)

    assert np.array_equal(run(3.0), run(3.0))
    assert not np.array_equal(run(3.0), run(4.0))


def test_fmu_state_and_its_serialisation_restore_the_generator_exactly(open_encoder):
    enc = open_encoder({"noise_std_q_l1": 0.01, "noise_std_q_l2": 0.02, "seed": 9.0})
    enc.set(TRUE, [0.3, 0.1, -0.2, 0.7])
    trajectory(enc, 17)
    saved = enc.get_state()
    blob = bytes(enc.slave.serializeFMUState(saved))
    after_save = trajectory(enc, 100, t0=0.17)
    enc.set_state(saved)
    assert np.array_equal(trajectory(enc, 100, t0=0.17), after_save)
    state = enc.slave.deserializeFMUState(blob)
    enc.set_state(state)
    assert np.array_equal(trajectory(enc, 100, t0=0.17), after_save)
    other = open_encoder({"noise_std_q_l1": 0.01, "noise_std_q_l2": 0.02, "seed": 9.0})
    other.set_state(other.slave.deserializeFMUState(blob))  # another instance continues the same trajectory
    assert np.array_equal(trajectory(other, 100, t0=0.17), after_save)
    assert not any(m.startswith("[error]") for m in enc.messages + other.messages)


@pytest.mark.parametrize("rng_state", ["garbage", json.dumps([3, [1, 2], None]), json.dumps({"a": 1}),
                                       json.dumps([3, [0] * 624 + [700], None]), json.dumps([3, [0] * 625, "x"]),
                                       json.dumps([3, [-1] * 625, None])])
def test_a_state_with_a_bad_generator_state_is_refused(open_encoder, rng_state):
    enc = open_encoder({"noise_std_q_l1": 0.01})
    enc.set(TRUE, [0.3, 0.1, -0.2, 0.7])
    enc.step(0.0, 0.01)
    state = enc.get_state()
    good = bytes(enc.slave.serializeFMUState(state))
    bad = json.dumps(dict(json.loads(good), rng_state=rng_state)).encode()
    expected = trajectory(enc, 5, t0=0.01)
    enc.set_state(state)
    with pytest.raises(FMICallException, match="status 3"):  # fmi2Error from deSerializeFMUstate itself
        enc.set_state(enc.slave.deserializeFMUState(bad))
    assert any("setFMUstate refused" in m and "rng_state is not a state of random.Random" in m for m in enc.messages)
    assert np.array_equal(trajectory(enc, 5, t0=0.01), expected)  # unchanged


@pytest.mark.parametrize("name, value, reason", [
    ("counts_q_l1", 4096.5, "must be a whole number >= 0"), ("counts_q_m2", -4096.0, "must be a whole number >= 0"),
    ("counts_q_l2", math.inf, "must be a whole number >= 0"), ("noise_std_q_m1", -0.01, "must be finite and >= 0"),
    ("noise_std_q_l1", math.nan, "must be finite and >= 0"), ("offset_q_l2", math.inf, "must be finite"),
    ("seed", 1.5, "must be a whole number >= 0"), ("seed", -1.0, "must be a whole number >= 0"),
])
def test_bad_parameters_are_named_at_initialisation_and_every_step_is_refused(open_encoder, name, value, reason):
    enc = open_encoder(initialize=False)
    with pytest.raises(FmuError, match=f"initialisation failed: .*EncoderParameters: {name} = .* {reason}"):
        enc.initialize({name: value})
    for k in range(2):
        with pytest.raises(FmuError, match=f"doStep refused: .*{name}"):
            enc.step(0.01 * k, 0.01)


@pytest.mark.parametrize("role", ["plant", "controller"])
def test_a_scenario_refuses_the_encoder_as_a_plant_or_a_controller(role):
    raw = scenario()
    raw[role].update(fmu="Encoder", parameters={"counts_q_l1": 1.5})  # its parameters are not checked then
    with pytest.raises(ScenarioError) as refused:
        resolved_scenario(raw)
    others = "FlexJointPlant" if role == "plant" else "PiPbc, SatPbc, SatIntPbc"
    expected = f"test.toml: {role}.fmu: Encoder is a sensor model, not a {role}; use one of {others}"
    assert refused.value.problems == [expected]
