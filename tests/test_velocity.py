"""The PI-PBC's velocity estimators: against analytic derivatives and an independent ZOH filter, in the FMU too."""
import json
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy import signal

from fmus.controller import pi_pbc
from fmus.parameters import ParameterError
from fmus.signals import ANGLES, RATES, names
from orchestrator.cosim.instance import FmuError, FmuInstance

Q, DQ = list(names(ANGLES)), list(names(RATES))
V = list(names(pi_pbc.VELOCITY_SIGNALS))
OUTPUTS = ["i_m1", "i_m2", "H_c", *V]
#: q(t) = A sin(w t + phase) per angle: amplitudes [rad], frequencies [rad/s], phases.
AMPLITUDE, OMEGA = np.array([0.5, -0.3, 0.8, 0.2]), np.array([3.0, 5.0, 2.0, 7.0])
PHASE = np.array([0.0, 1.0, 2.0, 3.0])


def q_of(t):
    return AMPLITUDE * np.sin(OMEGA * t + PHASE)


def dq_of(t):
    return AMPLITUDE * OMEGA * np.cos(OMEGA * t + PHASE)


def run_law(P, times):
    """The law's estimates at the communication points ``times`` (t_0 first), for the sampled q(t)."""
    memory, v = pi_pbc.START, []
    for k, t in enumerate(times):
        q = list(q_of(t))
        v.append(pi_pbc.velocities(P, memory, q, [math.nan] * 4))  # the rates are not read
        if k + 1 < len(times):
            memory = pi_pbc.next_memory(P, memory, q, times[k + 1] - t)
    return np.array(v)


def difference_error(h, stop=2.0):
    """Max |v_k - dq(t_k)| of "difference" at step h over (0, stop], with its leading term h/2 max|q''|."""
    times = np.arange(round(stop / h) + 1) * h
    v = run_law(pi_pbc.Parameters(velocity_source="difference"), times)
    return np.abs(v[1:] - dq_of(times[1:, None])).max(axis=0)


def test_difference_converges_with_order_one():
    """Backward difference: error h/2 |q''| + O(h^2), so it halves with h (observed order ~1 per angle)."""
    steps = [4e-3, 2e-3, 1e-3, 5e-4]
    errors = np.array([difference_error(h) for h in steps])
    orders = np.log2(errors[:-1] / errors[1:])
    print("difference: max errors", errors.max(axis=1), "observed orders", orders.round(4).tolist())
    assert np.all(np.abs(orders - 1.0) < 0.02)
    leading = steps[-1] / 2 * AMPLITUDE * OMEGA**2  # max over t of h/2 |q''(t)|, reached within 2 s
    assert errors[-1] == pytest.approx(np.abs(leading), rel=0.01)


def test_difference_at_a_small_step_is_the_derivative():
    error = difference_error(1e-6, stop=0.01)
    print("difference at h = 1e-6: max error", error.max())
    assert np.all(error <= 1e-5 * np.abs(AMPLITUDE * OMEGA))


def test_difference_uses_the_length_of_the_last_step():
    """Variable steps: v_k = (q_k - q_{k-1}) / (t_k - t_{k-1}) exactly, and 0 at the first sample."""
    P = pi_pbc.Parameters(velocity_source="difference")
    times = np.cumsum([0.0, 1e-3, 3e-3, 5e-4, 2e-3, 1e-2])
    v = run_law(P, times)
    assert list(v[0]) == [0.0] * 4
    for k in range(1, len(times)):
        expected = [(a - b) / (times[k] - times[k - 1]) for a, b in zip(q_of(times[k]), q_of(times[k - 1]))]
        assert list(v[k]) == expected


def zoh_filter(tau, times, q):
    """s/(tau s + 1) of the samples q held over each step, from rest on q[0]: scipy's lsim, input held."""
    A, B, C, D = [[-1.0 / tau]], [[1.0 / tau]], [[-1.0 / tau]], [[1.0 / tau]]
    _, v, _ = signal.lsim((A, B, C, D), q, times, X0=[q[0]], interp=False)
    return v


@pytest.mark.parametrize("tau", [0.004, 0.05])
def test_filtered_is_the_exact_zoh_response(tau):
    """Per angle, the law's estimate equals scipy's zero-order-hold simulation of s/(tau s + 1)."""
    h = 1e-3
    times = np.arange(2001) * h
    v = run_law(pi_pbc.Parameters(velocity_source="filtered", tau_v=tau), times)
    samples = q_of(times[:, None])
    for j in range(4):
        expected = zoh_filter(tau, times, samples[:, j])
        error = np.abs(v[:, j] - expected).max()
        print(f"filtered, tau = {tau}, angle {j}: max |v - v_lsim| = {error:.2e}")
        assert error <= 1e-9 * np.abs(expected).max()
    assert list(v[0]) == [0.0] * 4  # at rest on q_0


def test_filtered_with_variable_steps_is_the_exact_zoh_response():
    """Each step discretised for its own length: scipy's cont2discrete per step."""
    tau, P = 0.01, pi_pbc.Parameters(velocity_source="filtered", tau_v=0.01)
    times = np.cumsum([0.0] + [1e-3, 4e-3, 2.5e-4, 2e-2, 1e-3] * 20)
    v = run_law(P, times)
    z = q_of(times[0])
    for k, t in enumerate(times):
        q = q_of(t)
        assert v[k] == pytest.approx((q - z) / tau, rel=1e-12, abs=1e-12)
        if k + 1 < len(times):
            Ad, Bd, *_ = signal.cont2discrete(tuple(np.array([[x]]) for x in (-1 / tau, 1 / tau, 0.0, 0.0)),
                                              times[k + 1] - t)
            z = Ad[0, 0] * z + Bd[0, 0] * q


def test_filtered_tends_to_the_filtered_derivative_of_the_smooth_signal():
    """Against the continuous filter of the smooth q (closed form): the held input costs O(h), order ~1."""
    tau = 0.02
    a, w, phase = AMPLITUDE[0], OMEGA[0], PHASE[0]
    g = a * w / (1 + (w * tau) ** 2)

    def continuous(t):  # steady state g (cos + w tau sin), plus the transient that starts it at rest
        steady = g * (np.cos(w * t + phase) + w * tau * np.sin(w * t + phase))
        return steady - g * (np.cos(phase) + w * tau * np.sin(phase)) * np.exp(-t / tau)

    errors = []
    for h in (2e-3, 1e-3, 5e-4):
        times = np.arange(round(1.0 / h) + 1) * h
        v = run_law(pi_pbc.Parameters(velocity_source="filtered", tau_v=tau), times)[:, 0]
        errors.append(np.abs(v - continuous(times)).max())
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    print("filtered vs continuous: max errors", errors, "observed orders", orders.round(4).tolist())
    assert np.all(np.abs(orders - 1.0) < 0.05)


def test_measured_passes_the_rates_through():
    P, dq = pi_pbc.Parameters(), [0.1, -0.2, 0.3, 1e300]
    assert pi_pbc.velocities(P, pi_pbc.START, [1.0] * 4, dq) == tuple(dq)


def test_used_inputs():
    assert pi_pbc.used_inputs(pi_pbc.Parameters()) == pi_pbc.INPUTS
    for source in ("difference", "filtered"):
        assert pi_pbc.used_inputs(pi_pbc.Parameters(velocity_source=source)) == ("q_l1", "q_l2", "q_m1", "q_m2")


@pytest.mark.parametrize("bad, message", [
    (dict(velocity_source="estimated"), "velocity_source = 'estimated' must be 'measured' or 'difference' or"),
    (dict(tau_v=0.0), "tau_v = 0.0 must be finite and > 0"),
    (dict(tau_v=-1e-3), "tau_v = -0.001 must be finite and > 0"),
    (dict(tau_v=math.nan, velocity_source="difference"), "tau_v = nan must be finite and > 0"),
])
def test_bad_velocity_parameters_are_refused(bad, message):
    with pytest.raises(ParameterError, match=message) as caught:
        pi_pbc.Parameters(**bad)
    assert caught.value.names == (next(iter(bad)),)


# -- the FMU, through fmpy --

@pytest.fixture
def open_pi(open_fmu):
    return lambda **parameters: open_fmu("PiPbc", parameters=parameters)


#: Variable communication steps [s], repeated.
STEPS = [1e-3, 2e-3, 5e-4, 1e-3, 3e-3]


def drive(fmu, n, t0=0.0, k0=0, rates=math.nan):
    """Set q(t_k) (rates: NaN unless given), read every output, step; return the outputs and the times."""
    rows, times, t = [], [], t0
    for k in range(k0, k0 + n):
        fmu.set(Q + DQ, [*q_of(t), *([rates] * 4 if not callable(rates) else rates(t))])
        rows.append(fmu.get(OUTPUTS))
        times.append(t)
        h = STEPS[k % len(STEPS)]
        fmu.step(t, h)
        t += h
    return rows, times


def test_difference_fmu_gives_the_law_on_the_difference_quotient(open_pi):
    """The rates are NaN and unread; the command is the law's with (q_k - q_{k-1}) / h_k, bit for bit."""
    P = pi_pbc.Parameters(velocity_source="difference", K_Pl2=0.3)
    rows, times = drive(open_pi(velocity_source="difference", K_Pl2=0.3), 60)
    for k, (row, t) in enumerate(zip(rows, times)):
        q = [float(x) for x in q_of(t)]
        h = STEPS[(k - 1) % len(STEPS)]  # the step as given to doStep, not t_k - t_{k-1} rounded
        v = [0.0] * 4 if k == 0 else [(a - b) / h for a, b in zip(q, q_of(times[k - 1]))]
        assert row == [*pi_pbc.control(P, [], q + v), pi_pbc.storage(P, [], q + v), *v], k


def test_filtered_fmu_gives_the_law_on_the_zoh_filter(open_pi):
    tau = 0.01
    P = pi_pbc.Parameters(velocity_source="filtered", tau_v=tau)
    rows, times = drive(open_pi(velocity_source="filtered", tau_v=tau), 60)
    z = q_of(0.0)
    for k, (row, t) in enumerate(zip(rows, times)):
        q = q_of(t)
        v = list((q - z) / tau)
        assert row[3:] == pytest.approx(v, rel=1e-12, abs=1e-12)
        assert row[:2] == pytest.approx(pi_pbc.control(P, [], list(q) + v), rel=1e-12, abs=1e-12)
        if k + 1 < len(times):
            z = q + (z - q) * math.exp(-STEPS[k % len(STEPS)] / tau)


@pytest.mark.parametrize("source", ["difference", "filtered"])
def test_state_restore_brings_the_estimator_memory_back(open_pi, source):
    """Save mid-run, run on, restore (directly and through serialisation), rerun: the same outputs bit for bit."""
    fmu = open_pi(velocity_source=source)
    drive(fmu, 7)  # the last step was 3 ms: h_prev differs from the next one's
    t = sum(STEPS[k % len(STEPS)] for k in range(7))
    saved = fmu.get_state()
    blob = fmu.slave.serializeFMUState(saved)
    first, _ = drive(fmu, 20, t, 7)
    assert any(v != 0.0 for row in first for v in row[3:])
    fmu.set_state(saved)
    assert drive(fmu, 20, t, 7)[0] == first
    other = open_pi(velocity_source=source)
    drive(other, 3)  # a different memory, overwritten by the restore
    other.set_state(other.slave.deserializeFMUState(blob))
    assert drive(other, 20, t, 7)[0] == first


def test_a_state_with_a_latched_memory_needs_a_step_length(open_pi):
    fmu = open_pi(velocity_source="difference")
    drive(fmu, 2)
    state = json.loads(bytes(fmu.slave.serializeFMUState(fmu.get_state())).decode())
    state["h_prev"] = 0.0
    before = fmu.get(OUTPUTS)
    with pytest.raises(FMICallException, match="status 3"):  # fmi2Error from deSerializeFMUstate, the FMU unchanged
        fmu.set_state(fmu.slave.deserializeFMUState(json.dumps(state).encode()))
    assert any("setFMUstate refused" in m and "h_prev = 0.0 must be > 0 once estimator_started is true" in m
               for m in fmu.messages)
    assert fmu.get(OUTPUTS) == before


def test_measured_fmu_is_the_law_on_its_rate_inputs(open_pi):
    """The default: i_m, H_c are the law's on the inputs, bit for bit, the memory never matters; v_* = dq_*."""
    P = pi_pbc.Parameters()
    for fmu in (open_pi(), open_pi(velocity_source="measured", tau_v=1e-3)):
        rows, times = drive(fmu, 40, rates=lambda t: list(dq_of(t) + 0.25))
        for row, t in zip(rows, times):
            y = [*q_of(t), *(dq_of(t) + 0.25)]
            y = [float(x) for x in y]
            assert row == [*pi_pbc.control(P, [], y), pi_pbc.storage(P, [], y), *y[4:]]


@pytest.mark.parametrize("bad, message", [
    ({"velocity_source": "observer"}, "velocity_source = 'observer' must be"),
    ({"velocity_source": "filtered", "tau_v": 0.0}, "tau_v = 0.0 must be finite and > 0"),
])
def test_fmu_refuses_bad_velocity_parameters(fmu_paths, bad, message):
    with FmuInstance(fmu_paths["PiPbc"], "bad_velocity") as inst:
        with pytest.raises(FmuError, match=f"initialisation failed: .*{message}"):
            inst.initialize(bad)


def test_difference_closes_the_loop_like_the_measured_rates(fmu_paths, open_pi):
    """Plant and PI-PBC at 1 ms for 2 s (Gauss-Seidel by hand): the angles stay within 1e-3 rad of the loop on
    the plant's rates while the robot swings by about 0.9 rad (observed: 4.5e-4 rad)."""
    h, n = 1e-3, 2000
    trajectories = []
    for source in ("measured", "difference"):
        with FmuInstance(fmu_paths["FlexJointPlant"], f"plant_{source}") as plant:
            plant.initialize()
            ctrl, rows = open_pi(velocity_source=source), []
            for k in range(n):
                ctrl.set(Q + DQ, plant.get(Q + DQ))
                plant.set(["i_m1", "i_m2"], ctrl.get(["i_m1", "i_m2"]))
                rows.append(plant.get(Q))
                plant.step(k * h, h)
                ctrl.step(k * h, h)
        trajectories.append(np.array(rows))
    measured, difference = trajectories
    print("closed loop, 2 s at 1 ms: max |q_difference - q_measured| =", np.abs(difference - measured).max())
    assert np.abs(measured).max() > 0.8
    assert np.abs(difference - measured).max() < 1e-3
