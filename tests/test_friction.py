"""Motor friction with exact stick, and the amplifier's dead zone: equations, event location, FMU."""
import json
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.integrate import solve_ivp

from fmus.numerics import Tolerances, dopri5_hybrid, dopri5_integrate
from fmus.parameters import ParameterError
from fmus.plant import flexjoint, friction, motion
from fmus.signals import names
from orchestrator.cosim.instance import FmuError, FmuInstance

TOL = Tolerances()
OUT = list(names(flexjoint.OUTPUTS))
#: Friction on both motors, with a Stribeck part.
FRICTION = dict(F_s1=0.5, F_c1=0.3, v_s1=0.02, F_s2=0.2, F_c2=0.1, v_s2=0.05)
P_FRICTION = flexjoint.PlantParameters(**FRICTION)


def run(P, commands, h=1e-3, x=None):
    """``motion.step`` over ``commands`` (one pair per step) from ``x`` (default: at rest at 0).

    Returns the states and modes after each step, the initial mode first.
    """
    x = list(x or [0.0] * 8)
    mode = list(flexjoint.settled_mode(P, x, flexjoint.motor_torque(P, *commands[0]), flexjoint.FREE))
    h_next, states, modes = h, [x], [list(mode)]
    for i_m in commands:
        x, h_next, _ = motion.step(P, list(x), flexjoint.motor_torque(P, *i_m), mode, h, TOL, h_next,
                                   *motion.buffers(8))
        states.append(x)
        modes.append(list(mode))
    return states, modes


def hybrid(f, events, switch, P, held, z, duration, h_start, tol=TOL):
    """:func:`dopri5_hybrid` over a copy of ``z``, with fresh buffers: ``(z, h_next)`` (the mode changes in ``held``)."""
    n = len(z)
    z, h_next, _ = dopri5_hybrid(f, events, switch, P, held, list(z), duration, tol, h_start, [0.0] * n, [0.0] * n,
                                 tuple([0.0] * n for _ in range(5)))
    return z, h_next


def timed():
    """The plant's hybrid system with time appended to the state, and the list of ``(t, motors)`` of its switches."""
    switches = []

    def switch_timed(P, z, held, g):
        switches.append((z[-1], tuple(i for i in (0, 1) if g[i] < 0.0)))
        motion.switch(P, z, held, g)

    return (lambda P, z, held: motion.derivatives(P, z, held) + (1.0,)), motion.events, switch_timed, switches


@pytest.fixture
def open_plant(fmu_paths):
    opened = []

    def _open(parameters=None, commands=(0.0, 0.0)):
        inst = FmuInstance(fmu_paths["FlexJointPlant"], f"plant{len(opened)}")
        opened.append(inst)
        inst.initialize(parameters)
        inst.set(["i_m1", "i_m2"], list(commands))
        return inst

    yield _open
    for inst in opened:
        inst.close()


# -- stick ------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("motor", [0, 1])
def test_stuck_motor_stays_exactly_at_rest_while_the_links_swing(motor, sign):
    """20 s at 1 ms: the other motor swings the links, so T = k_s (q_l - q_m) + tau varies below F_s;
    the held motor's q_m is bit-constant, p_m == 0.0 and its mode stuck at every step."""
    F_s = (0.5, 0.4)[motor]
    P = flexjoint.PlantParameters(**{f"F_s{motor + 1}": F_s, f"F_c{motor + 1}": 0.3})
    other, amplitude = 1 - motor, (0.6, 0.1)[1 - motor]
    commands = []
    for k in range(20000):
        i_m = [0.0, 0.0]
        i_m[motor], i_m[other] = sign * 0.3, amplitude * math.sin(2.0 * k * 1e-3)
        commands.append(i_m)
    states, modes = run(P, commands)
    torques = [abs(flexjoint.other_torques(P, x, flexjoint.motor_torque(P, *u))[motor])
               for x, u in zip(states[1:], commands)]
    assert 0.32 < max(torques) < F_s  # T moves well away from tau, and stays below F_s
    assert max(abs(x[other]) for x in states) > 0.05  # the links swing
    assert all(x[2 + motor] == 0.0 and x[6 + motor] == 0.0 for x in states)  # no creep at all
    assert all(m[motor] == friction.STUCK for m in modes)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("motor", [0, 1])
def test_breakaway_threshold_is_exact(motor, sign):
    """At rest, springs relaxed (T = tau): |T| = F_s holds for 1 s; the next float above F_s breaks away
    in the first step, towards T."""
    P = P_FRICTION
    F_s = (P.F_s1, P.F_s2)[motor]
    for torque, stays in ((F_s, True), (math.nextafter(F_s, math.inf), False)):
        command = [0.0, 0.0]
        command[motor] = sign * torque
        states, modes = run(P, [[0.0, 0.0]] + [command] * (1000 if stays else 1))
        if stays:
            assert all(x == [0.0] * 8 for x in states)
            assert all(m[motor] == friction.STUCK for m in modes)
        else:
            assert modes[1][motor] == friction.STUCK and modes[2][motor] == sign
            assert sign * states[2][2 + motor] > 0.0 and sign * states[2][6 + motor] > 0.0


def test_breakaway_time_of_a_ramp_is_the_analytic_crossing():
    """One motor (I, D, the Stribeck law) under T = c t: it breaks away at t = F_s / c, located within
    event_tol after it, though the crossing falls inside an internal step."""
    I, D, F_s, F_c, v_s, c = 0.01, 0.1, 0.5, 0.3, 0.02, 4.7

    def f(P, z, mode):  # z = (t, q, p)
        if mode[0] == friction.STUCK:
            return 1.0, 0.0, 0.0
        v = z[2] / I
        return 1.0, v, c * z[0] - D * v + friction.friction_torque(mode[0], v, c * z[0], F_s, F_c, v_s)

    switches = []

    def switch(P, z, mode, g):
        switches.append(z[0])
        mode[0] = friction.at_rest(c * z[0], F_s)

    events = lambda P, z, mode: (friction.event(mode[0], z[2], c * z[0], F_s),)  # noqa: E731
    z, mode, h_next = [0.0, 0.0, 0.0], [friction.STUCK], 1e-3
    for _ in range(200):
        z, h_next = hybrid(f, events, switch, None, mode, z, 1e-3, h_next)
    assert len(switches) == 1 and mode == [1.0] and z[1] > 0.0
    assert 0.0 < switches[0] - F_s / c <= TOL.event_tol


def test_breakaway_of_the_plant_matches_a_tight_reference():
    """Motor 1 stuck under tau = 0.3 while link 1 swings out: T_1 = 0.3 + k_s1 (q_l1 - q_m1) reaches F_s1.
    The located breakaway agrees with scipy's event on the stuck dynamics (DOP853, rtol 1e-12)."""
    P = flexjoint.PlantParameters(F_s1=0.5, F_c1=0.3)
    x0 = flexjoint.InitialState(dq_l1_0=0.3).state(P)
    tau = flexjoint.motor_torque(P, 0.3, 0.0)

    def stuck(t, z):
        return flexjoint.derivatives_in_mode(P, list(z), tau, [friction.STUCK, 1.0])

    crossing = lambda t, z: P.F_s1 - abs(flexjoint.other_torques(P, z, tau)[0])  # noqa: E731
    crossing.terminal = True
    ref = solve_ivp(stuck, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-14, events=crossing)
    t_ref = ref.t_events[0][0]

    f, events, switch, switches = timed()
    z, mode, h_next = x0 + [0.0], list(flexjoint.settled_mode(P, x0, tau, flexjoint.FREE)), 1e-3
    while not switches:
        z, h_next = hybrid(f, events, switch, P, (tau, mode), z, 1e-3, h_next)
    assert switches[0][1] == (0,) and mode[0] == 1.0
    assert abs(switches[0][0] - t_ref) < 1e-9


# -- slip -> stick ----------------------------------------------------------------------------------------------

def _slip_reference(P, x0, tau, direction):
    """scipy's solution of motor 2 slipping in ``direction`` until its velocity reaches 0: (t, state)."""
    mode = [friction.STUCK, direction]  # motor 1 stays stuck meanwhile
    stop = lambda t, z: z[7]  # noqa: E731
    stop.terminal = True
    sol = solve_ivp(lambda t, z: flexjoint.derivatives_in_mode(P, list(z), tau, mode), (0.0, 1.0), x0,
                    method="DOP853", rtol=1e-12, atol=1e-14, events=stop)
    return sol.t_events[0][0], sol.y_events[0][0]


def test_slipping_motor_sticks_where_its_velocity_reaches_zero():
    """Motor 2 coasts from 0.5 rad/s under a small torque (|T| <= F_s): it stops when and where the
    reference does, sticks there, and stays exactly at rest for the rest of 2 s."""
    P = P_FRICTION
    x0 = flexjoint.InitialState(dq_m2_0=0.5).state(P)
    tau = flexjoint.motor_torque(P, 0.0, 0.05)
    t_stop, x_stop = _slip_reference(P, x0, tau, 1.0)

    f, events, switch, switches = timed()
    z, mode, h_next = x0 + [0.0], list(flexjoint.settled_mode(P, x0, tau, flexjoint.FREE)), 1e-3
    assert mode[1] == 1.0
    while not switches:
        z, h_next = hybrid(f, events, switch, P, (tau, mode), z, 1e-3, h_next)
    assert abs(switches[0][0] - t_stop) < 1e-9 and mode[1] == friction.STUCK
    assert z[7] == 0.0 and abs(z[3] - x_stop[3]) < 1e-10

    states, modes = run(P, [(0.0, 0.05)] * 2000, x=x0)
    first = next(k for k, m in enumerate(modes) if m[1] == friction.STUCK)
    assert first == math.ceil(t_stop / 1e-3)
    held = states[first][3]
    assert all(x[3] == held and x[7] == 0.0 for x in states[first:])
    assert all(m[1] == friction.STUCK for m in modes[first:])


def test_slipping_motor_reverses_where_the_torque_exceeds_f_s():
    """Against |T| > F_s motor 2 does not stick when its velocity reaches zero: it slips on, towards T."""
    P = P_FRICTION
    x0 = flexjoint.InitialState(dq_m2_0=0.5).state(P)
    t_stop, _ = _slip_reference(P, x0, flexjoint.motor_torque(P, 0.0, -0.5), 1.0)
    states, modes = run(P, [(0.0, -0.5)] * 200, x=x0)
    directions = [m[1] for m in modes]
    reversal = directions.index(-1.0)
    assert set(directions[:reversal]) == {1.0} and set(directions[reversal:]) == {-1.0}
    assert reversal == math.ceil(t_stop / 1e-3)
    assert states[-1][7] < 0.0 and states[-1][3] < states[reversal][3]


# -- energy -----------------------------------------------------------------------------------------------------

def test_energy_balance_holds_over_a_stick_slip_run():
    """H(t) - H(0) = supplied - dissipated (viscous and friction) to 1e-8 of the energy turned over, along
    8 s of commands that make both motors stick and slip; friction never supplies energy."""
    P = P_FRICTION
    rng = np.random.default_rng(4)
    commands = rng.uniform(-0.8, 0.8, size=(40, 2))
    commands[::3] = 0.05  # small commands: the motors come to rest and stick
    x0 = [0.0] * 8
    z, h_next = x0 + [0.0, 0.0, 0.0], 1e-3  # the state, then time, supplied and dissipated energy
    mode = list(flexjoint.settled_mode(P, x0, (0.0, 0.0), flexjoint.FREE))
    seen = set()

    def f_energy(P, z, held):
        dissipated, supplied = flexjoint.power_flows(P, z[:8], held[0], held[1])
        return motion.derivatives(P, z, held) + (1.0, supplied, dissipated)

    def switch_seen(P, z, held, g):
        before = list(held[1])
        motion.switch(P, z, held, g)
        seen.update((i, before[i] == friction.STUCK, held[1][i] == friction.STUCK) for i in (0, 1)
                    if held[1][i] != before[i])

    for k in range(8000):
        tau = flexjoint.motor_torque(P, *commands[k // 200])
        mode[:] = flexjoint.settled_mode(P, z, tau, mode)
        z, h_next = hybrid(f_energy, motion.events, switch_seen, P, (tau, mode), z, 1e-3, h_next)
        x, supplied, dissipated = z[:8], z[9], z[10]
        friction_power = -sum(F * v for F, v in zip(flexjoint.friction_torques(P, x, tau, mode),
                                                     flexjoint.velocities(P, x)[2:]))
        assert friction_power >= 0.0
        change = flexjoint.hamiltonian(P, x) - flexjoint.hamiltonian(P, x0)
        assert abs(change - (supplied - dissipated)) <= 1e-8 * (abs(supplied) + dissipated)
    assert {(i, True, False) for i in (0, 1)} <= seen and {(i, False, True) for i in (0, 1)} <= seen
    assert dissipated > 0.1


# -- friction and dead zone off: today's plant, bit for bit ------------------------------------------------------

ZERO = dict(F_s1=0.0, F_s2=0.0, F_c1=0.0, F_c2=0.0, v_s1=0.0, v_s2=7.0, i_dz1=0.0, i_dz2=0.0)


def _old_torque(P, i_m1, i_m2):
    """The amplifier before the dead zone existed: the clip alone."""
    clip = lambda i, i_max: max(-i_max, min(i_max, i)) if math.isfinite(i) else 0.0  # noqa: E731
    return P.k_tau1 * clip(i_m1, P.i_max1), P.k_tau2 * clip(i_m2, P.i_max2)


def test_without_friction_the_step_is_the_plain_dopri5(monkeypatch):
    """With F_s = 0 (default, or set explicitly) the step calls exactly the old integration, and never the
    hybrid integrator: states and step proposals equal, bit for bit."""
    def refuse(*args, **kwargs):
        raise AssertionError("the hybrid integrator ran without friction")

    monkeypatch.setattr(motion, "dopri5_hybrid", refuse)
    rng = np.random.default_rng(3)
    commands = rng.uniform(-1.6, 1.6, size=(300, 2))
    for P in (flexjoint.PlantParameters(), flexjoint.PlantParameters(**ZERO)):
        x, h_next, mode = [0.0] * 8, 1e-3, list(flexjoint.FREE)
        x_old, h_old = list(x), h_next
        for i_m in commands:
            tau = flexjoint.motor_torque(P, *i_m)
            x, h_next, _ = motion.step(P, list(x), tau, mode, 2e-3, TOL, h_next, *motion.buffers(8))
            x_old, h_old, _ = dopri5_integrate(flexjoint.derivatives, P, tau, list(x_old), 2e-3, TOL.rtol, TOL.atol,
                                               h_old, [0.0] * 8, [0.0] * 8)
            assert (x, h_next) == (x_old, h_old) and mode == list(flexjoint.FREE)


def test_without_dead_zone_the_torque_is_the_old_clip_bit_for_bit():
    P = flexjoint.PlantParameters()
    values = [0.0, -0.0, 5e-324, -5e-324, 0.3, -0.7, 1.2, -1.2, 1.2000000000000002, 3.0, -math.inf, math.nan]
    for i in values:
        new, old = flexjoint.motor_torque(P, i, -i), _old_torque(P, i, -i)
        assert [(v, math.copysign(1.0, v)) for v in new] == [(v, math.copysign(1.0, v)) for v in old]


def test_fmu_with_friction_and_dead_zone_zero_is_the_default_fmu(open_plant):
    """The FMU at its defaults and with every new parameter set to 0 (v_s to anything): every output after
    every step equal, bit for bit, over 3 s of commands with clipping, zeros and -0.0."""
    rng = np.random.default_rng(5)
    commands = rng.uniform(-1.6, 1.6, size=(100, 2))
    commands[::7], commands[3::11] = 0.0, -0.0
    rows = []
    for parameters in (None, ZERO):
        plant, got = open_plant(parameters), []
        for k in range(3000):
            plant.set(["i_m1", "i_m2"], list(commands[k // 30]))
            plant.step(k * 1e-3, 1e-3)
            got.append(plant.get(OUT))
        rows.append(np.array(got))
    assert rows[0].tobytes() == rows[1].tobytes()
    assert np.abs(rows[0][:, :4]).max() > 0.1 and not rows[0][:, 11:15].any()  # it moved; F_f = stuck = 0


# -- dead zone --------------------------------------------------------------------------------------------------

def test_dead_zone_then_clip():
    P = flexjoint.PlantParameters(i_dz1=0.12, i_dz2=0.5, k_tau2=2.0)
    assert flexjoint.motor_torque(P, 0.12, -0.5) == (0.0, -0.0)
    assert flexjoint.motor_torque(P, -0.62, 0.9) == pytest.approx((-0.5, 0.8), abs=1e-15)
    assert flexjoint.motor_torque(P, 1.32, -1.7) == pytest.approx((1.2, -2.4), abs=1e-15)  # clipped after
    assert flexjoint.motor_torque(P, 5.0, math.nan) == (1.2, 0.0)


@pytest.mark.parametrize("reading", [dict(i_dz1=0.12, i_dz2=0.12),
                                     dict(F_s1=0.12, F_c1=0.12, F_s2=0.12, F_c2=0.12)],
                         ids=["dead zone", "friction"])
def test_commands_within_0_12_provoke_no_displacement(open_plant, reading):
    """The paper's observation, in either reading: from rest at q* no |u_i| <= 0.12 A moves the robot at all
    (1 s, bit for bit); 0.125 A does."""
    q_star = {"q_l1_0": -1.0, "q_m1_0": -1.0, "q_l2_0": 1.0, "q_m2_0": 1.0}
    plant = open_plant({**reading, **q_star})
    start = plant.get(OUT[:8])
    for k, u in enumerate([(0.12, -0.12), (-0.12, 0.12), (0.05, 0.0)] * 333):
        plant.set(["i_m1", "i_m2"], list(u))
        plant.step(k * 1e-3, 1e-3)
        assert plant.get(OUT[:8]) == start
    plant.set(["i_m1", "i_m2"], [0.125, -0.125])
    for k in range(100):
        plant.step(1.0 + k * 1e-3, 1e-3)
    q_l1, q_l2, q_m1, q_m2 = plant.get(OUT[:4])
    assert q_m1 > -1.0 and q_m2 < 1.0 and q_l1 > -1.0


# -- the FMU ----------------------------------------------------------------------------------------------------

def _stick_slip_commands(steps):
    rng = np.random.default_rng(8)
    commands = rng.uniform(-0.8, 0.8, size=(steps // 100 + 1, 2))
    commands[::2] = (0.1, -0.05)
    return [tuple(commands[k // 100]) for k in range(steps)]


def test_fmu_agrees_with_its_equations_under_friction(open_plant):
    """Every output, friction torques and stuck flags included, equals motion.step and flexjoint.outputs."""
    commands = _stick_slip_commands(1500)
    plant = open_plant(FRICTION)
    states, modes = run(P_FRICTION, commands)
    flags = set()
    for k, i_m in enumerate(commands):
        plant.set(["i_m1", "i_m2"], list(i_m))
        assert plant.get(OUT) == list(flexjoint.outputs(P_FRICTION, states[k], i_m, False, modes[k]))
        plant.step(k * 1e-3, 1e-3)
        flags.add(tuple(plant.get(["stuck1", "stuck2"])))
    assert (1.0, 1.0) in flags and {0.0} < {f[0] for f in flags} and {0.0} < {f[1] for f in flags}


def test_fmu_starts_stuck_at_rest_within_f_s(open_plant):
    """The mode at exitInitializationMode, from the initial state and the commands set before it."""
    at_rest = open_plant({**FRICTION, "i_m1": 0.4, "i_m2": -0.3}, commands=(0.4, -0.3))
    assert at_rest.get(["stuck1", "stuck2", "F_f1", "F_f2"]) == [1.0, 0.0, -0.4, 0.2]
    moving = open_plant({**FRICTION, "dq_m1_0": -0.1})
    assert moving.get(["stuck1", "stuck2"]) == [0.0, 1.0]
    assert moving.get(["F_f1"])[0] == pytest.approx(friction.slip_magnitude(-0.1, 0.5, 0.3, 0.02))


def test_fmu_holds_a_stuck_motor_for_20_s(open_plant):
    """Through fmpy: both motors stuck while the links oscillate about preloaded springs; q_m and dq_m
    of both bit-constant (0.0) for 20 s."""
    plant = open_plant({**FRICTION, "q_l1_0": 0.02, "q_l2_0": -0.02}, commands=(0.2, 0.05))
    seen = []
    for k in range(20000):
        plant.step(k * 1e-3, 1e-3)
        seen.append(plant.get(["q_m1", "q_m2", "dq_m1", "dq_m2", "stuck1", "stuck2", "q_l1"]))
    seen = np.array(seen)
    assert not seen[:, :4].any() and (seen[:, 4:6] == 1.0).all()
    assert np.ptp(seen[:, 6]) > 0.01  # the links moved


def test_fmu_state_restores_the_mode(open_plant):
    """Save in mid stick-slip, run, restore (directly and through serialisation), rerun: identical outputs,
    stuck flags included; a state with an impossible mode is refused and changes nothing."""
    commands = _stick_slip_commands(900)
    plant = open_plant(FRICTION)

    def go(first, last):
        rows = []
        for k in range(first, last):
            plant.set(["i_m1", "i_m2"], list(commands[k]))
            rows.append(plant.get(OUT))
            plant.step(k * 1e-3, 1e-3)
        return np.array(rows)

    go(0, 350)  # then motor 1 is stuck, motor 2 slipping
    saved = plant.get_state()
    blob = bytes(plant.slave.serializeFMUState(saved))
    first = go(350, 900)
    assert len({tuple(r) for r in first[:, 13:15]}) > 1  # the mode changed along the way
    plant.set_state(saved)
    assert np.array_equal(go(350, 900), first)
    plant.set_state(plant.slave.deserializeFMUState(blob))
    assert np.array_equal(go(350, 900), first)

    state = json.loads(blob)
    assert state["motor_mode"] == [0.0, -1.0] and state["x"][7] < 0.0
    for mode in ([0.5, -1.0], [0.0, 0.0]):  # not a mode; motor 2 stuck while it moves
        before, seen = bytes(plant.slave.serializeFMUState(plant.get_state())), len(plant.messages)
        with pytest.raises(FMICallException, match="status 3"):  # fmi2Error from deSerializeFMUstate, the FMU unchanged
            plant.set_state(plant.slave.deserializeFMUState(json.dumps(dict(state, motor_mode=mode)).encode()))
        assert any("setFMUstate refused" in m and "mode" in m for m in plant.messages[seen:])
        assert bytes(plant.slave.serializeFMUState(plant.get_state())) == before


# -- parameters -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("bad, message", [
    (dict(F_s1=0.1, F_c1=0.2), "F_c1 = 0.2 must not exceed F_s1 = 0.1"),
    (dict(F_s2=-0.1), "F_s2 = -0.1 must be finite and >= 0"),
    (dict(F_s1=0.2, F_c1=-0.1), "F_c1 = -0.1 must be finite and >= 0"),
    (dict(i_dz2=-0.01), "i_dz2 = -0.01 must be finite and >= 0"),
    (dict(i_dz1=math.inf), "i_dz1 = inf must be finite"),
    (dict(F_s1=0.2, F_c1=0.1, v_s1=0.0), "v_s1 = 0.0 must be finite, and > 0 where F_s1 > F_c1"),
    (dict(F_s2=0.2, v_s2=-1.0), "v_s2 = -1.0 must be finite, and > 0 where F_s2 > F_c2"),
    (dict(v_s1=math.nan), "v_s1 = nan must be finite"),
])
def test_bad_friction_parameters_are_refused_by_name(bad, message):
    with pytest.raises(ParameterError, match=message) as raised:
        flexjoint.PlantParameters(**bad)
    assert set(raised.value.names) <= set(bad) | {"F_s1", "F_s2"} and raised.value.names


def test_coulomb_friction_needs_no_stribeck_velocity():
    P = flexjoint.PlantParameters(F_s1=0.2, F_c1=0.2, v_s1=0.0)
    assert friction.slip_magnitude(1.0, P.F_s1, P.F_c1, P.v_s1) == 0.2


def test_fmu_refuses_a_bad_friction_parameter_by_name(fmu_paths):
    with FmuInstance(fmu_paths["FlexJointPlant"], "bad") as inst:
        with pytest.raises(FmuError, match="initialisation failed: .*F_c2 = 0.3 must not exceed F_s2 = 0.2"):
            inst.initialize({"F_s2": 0.2, "F_c2": 0.3})
