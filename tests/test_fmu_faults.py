"""Wrong calls and bad values (issue 8): every FMU call returns a defined status and nothing crashes the host.

pythonfmu 0.7.0 lets an FMI 2.0 slave return only fmi2OK or fmi2Discard from doStep (an exception
becomes fmi2Fatal, and the host crashes later), and only fmi2OK from every other call. The FMUs log
what goes wrong, and their loader (orchestrator/fmu/loader) makes a call during which an error was
logged return fmi2Error / fmi3Error (3): a refused doStep, a refused setFMUstate, a value that cannot
be read. The cases that crashed the process before are run in a subprocess, so that a crash is a
failed assertion (a negative return code), not a lost test session.
"""
import json
import math
import os
import queue
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from conftest import scenario
from fmus import faults
from fmus.plant import flexjoint
from orchestrator.cosim.instance import FmuInstance
from orchestrator.fmu.build import build_all
from orchestrator.fmu.bundle import default_sources
from orchestrator.registry import MODELS

ROOT = Path(__file__).resolve().parents[1]
FATAL = 4
#: The status of a refused call: fmi2Error (the loader's, from the error logged), fmi3Error.
REFUSED = {2: 3, 3: 3}
#: fmi2Discard, fmi3Discard: the step was not made, a shorter one may be.
DISCARD = 2
PLANT_OUTPUTS = [s.name for s in flexjoint.OUTPUTS]


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request):
    return request.param


@pytest.fixture
def fmu_file(request, fmi):
    """``fmu_file(model)``: the path of a freshly built FMU of the test's FMI version."""
    if fmi == 2:
        paths = request.getfixturevalue("fmu_paths")
        return lambda model: paths[model]
    root = request.getfixturevalue("fmu3_root")
    return lambda model: root / "fmi3" / f"{model}.fmu"


@pytest.fixture
def open_fmu(fmu_file):
    opened = []

    def _open(model, parameters=None, initialize=True):
        inst = FmuInstance(fmu_file(model), f"{model}{len(opened)}")
        opened.append(inst)
        if initialize:
            inst.initialize(parameters)
        return inst

    yield _open
    for inst in opened:
        inst.close()


def all_messages(*instances):
    """Every message of the instances (each reaches its own instance: orchestrator.cosim.instance)."""
    return [m for inst in instances for m in inst.messages]


def run_isolated(code, *args, timeout=120):
    """Run ``code`` (a Python snippet) in a fresh interpreter that imports this worktree; return the process."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=ROOT)


class Child:
    """A Python snippet in a subprocess that imports this worktree, read line by line.

    :meth:`line` fails at once, with the return code and the end of stderr, when the process ends
    (a crash: a negative return code) instead of writing the line it waits for.
    """

    def __init__(self, code, *args):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        self.process = subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], cwd=ROOT,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self._lines = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.process.stdout:
            self._lines.put(line.strip())
        self._lines.put(None)

    def line(self, timeout=60):
        line = self._lines.get(timeout=timeout)
        if line is None:
            self.process.wait(timeout=timeout)
            pytest.fail(f"the process ended with return code {self.process.returncode}:\n"
                        f"{self.process.stderr.read()[-2000:]}")
        return line

    def interrupt(self):
        self.process.send_signal(signal.SIGINT)

    def finish(self, timeout=60):
        """Wait for the process to end; its return code and stderr."""
        try:
            self.process.wait(timeout=timeout)
        finally:
            self.process.kill()
        return self.process.returncode, self.process.stderr.read()


def serialized(inst):
    """The instance's whole state, serialised: equal bytes mean an unchanged instance."""
    state = inst.get_state()
    try:
        return inst.slave.serializeFMUState(state)
    finally:
        inst.slave.freeFMUState(state)


# -- 1. No exception leaves an FMI call, not even a KeyboardInterrupt -------------------------------------------

_INTERRUPTED_LOOP = """
    import json, signal, sys
    from orchestrator.cosim.instance import FmuError, FmuInstance
    from fmus import faults

    plant_path, ctrl_path, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    plant, ctrl = FmuInstance(plant_path, "plant"), FmuInstance(ctrl_path, "ctrl")
    plant.initialize()
    ctrl.initialize()
    counts = dict(fmu=0, host=0)
    other = []
    t, h = 0.0, 0.01
    print("ready", flush=True)
    # SIGINT is blocked except inside the try's body, so that it never lands on the loop's own lines
    # (outside the try, a KeyboardInterrupt would end this host: a race of the test, not of the FMUs)
    mask = signal.pthread_sigmask
    mask(signal.SIG_BLOCK, {signal.SIGINT})
    while True:
        try:
            if counts["fmu"] + counts["host"] + len(other) >= n:
                break
            mask(signal.SIG_UNBLOCK, {signal.SIGINT})
            ctrl.set(["q_l1", "q_l2", "q_m1", "q_m2"], plant.get(["q_l1", "q_l2", "q_m1", "q_m2"]))
            plant.set(["i_m1", "i_m2"], ctrl.get(["i_m1", "i_m2"]))
            plant.step(t, h)
            ctrl.step(t, h)
            t += h
            mask(signal.SIG_BLOCK, {signal.SIGINT})
            continue
        except KeyboardInterrupt:  # it arrived in this script or in fmpy, outside the FMU
            mask(signal.SIG_BLOCK, {signal.SIGINT})
            counts["host"] += 1
        except FmuError as error:  # the FMU caught it and refused the step
            mask(signal.SIG_BLOCK, {signal.SIGINT})
            last = plant.messages[-1:] + ctrl.messages[-1:]
            if any(faults.INTERRUPTED in m for m in last):
                counts["fmu"] += 1
            else:
                other.append(str(error))
        print("ack", flush=True)
    q = plant.get(["q_l1", "q_l2"])
    plant.close()
    ctrl.close()
    print(json.dumps(dict(counts, other=other, t=t, q=q)), flush=True)
"""


@pytest.mark.parametrize("fmi_version", [2, 3], ids=["fmi2", "fmi3"])
def test_ctrl_c_inside_fmu_calls_never_crashes_the_process(request, fmi_version):
    """SIGINT at random moments while a loop sets, steps and reads two FMUs: each interrupt is either a
    KeyboardInterrupt in the host or a step the FMU refuses as interrupted; the loop goes on, the process
    exits cleanly. (Before: the interrupt left doStep, pythonfmu released the slave twice: segfault.)"""
    if fmi_version == 2:
        paths = request.getfixturevalue("fmu_paths")
        plant, ctrl = paths["FlexJointPlant"], paths["SatIntPbc"]
    else:
        root = request.getfixturevalue("fmu3_root") / "fmi3"
        plant, ctrl = root / "FlexJointPlant.fmu", root / "SatIntPbc.fmu"
    rng = random.Random(8)
    signals, totals = 10, dict(fmu=0, host=0)
    for trial in range(3):
        child = Child(_INTERRUPTED_LOOP, plant, ctrl, signals)
        assert child.line() == "ready"
        for _ in range(signals):
            threading.Event().wait(rng.uniform(0.002, 0.03))
            child.interrupt()
            assert child.line() == "ack"
        summary = json.loads(child.line())
        returncode, stderr = child.finish()
        assert returncode == 0, f"trial {trial}: return code {returncode}\n{stderr[-2000:]}"
        assert "Fatal py exception" not in stderr
        assert summary["other"] == [], summary
        assert summary["t"] > 0.0 and all(math.isfinite(q) for q in summary["q"])  # it stepped on after each
        for key in totals:
            totals[key] += summary[key]
    assert totals["fmu"] >= 1, totals  # some interrupts did land inside an FMU call


_ENTRY_POINTS = """
    import importlib, inspect, json, sys, zipfile
    from pathlib import Path

    unzipped = Path(sys.argv[2])
    zipfile.ZipFile(sys.argv[1]).extractall(unzipped)
    resources = unzipped / "resources"
    sys.path.insert(0, str(resources))
    package = next(resources.glob("fc_*")).name
    glue = importlib.import_module(f"{package}.glue.slave").GlueSlave
    runtime = importlib.import_module(f"{package}.fmi_backend").Slave
    codes = importlib.import_module(f"{package}.glue.sigint").ENTRY_CODES
    overridden = [name for name in dir(runtime) if inspect.isfunction(getattr(runtime, name))
                  and getattr(glue, name) is not getattr(runtime, name)]
    marked = [name for name in dir(glue) if getattr(getattr(glue, name), "__code__", None) in codes]
    print(json.dumps([overridden, marked, len(codes) == len({getattr(glue, name).__code__ for name in marked})]))
"""


def test_the_sigint_guard_covers_every_method_of_the_runtime_that_the_glue_overrides(fmu_file, tmp_path):
    """Each such method marks itself (``fmus.glue.sigint.entry_point``); one that did not would let a SIGINT
    at its first instruction crash the host. Not marked: ``__init__`` (it puts the guard in front) and
    ``to_xml`` (only the build calls it). No other code is marked."""
    done = run_isolated(_ENTRY_POINTS, fmu_file("SatPbc"), tmp_path / "unzipped")
    assert done.returncode == 0, done.stderr[-2000:]
    overridden, marked, only_those = json.loads(done.stdout)
    assert "do_step" in marked and "_fmu_state_from_bytes" in marked
    assert set(marked) == set(overridden) - {"__init__", "to_xml"} and only_those


_INTERRUPTED_RUN = """
    import sys
    sys.path.insert(0, "tests")
    from conftest import resolved_scenario, scenario
    from orchestrator.cosim import master
    from orchestrator.cosim.system import open_system
    from fmus import faults

    fmu_dir, n = sys.argv[1], int(sys.argv[2])
    resolved = resolved_scenario(scenario("SatIntPbc", h_c=0.01, h_p=0.01, stop=1000.0))
    for k in range(n):
        with open_system(resolved, fmu_dir) as system:
            print("ready", flush=True)
            try:
                results = master.run(system, resolved.scenario)
                print("returned", results.status, flush=True)
            except KeyboardInterrupt as interrupt:
                print("reraised" if faults.INTERRUPTED in str(interrupt) else "host", flush=True)
"""


def test_ctrl_c_during_a_run_comes_out_of_the_master_as_keyboard_interrupt(fmu_dir):
    """Whether SIGINT lands in the master or inside an FMU call, master.run raises KeyboardInterrupt
    (the FMU's refused step is re-raised), never returns a 'diverged' run, and the process exits cleanly."""
    runs, seen = 12, []
    child = Child(_INTERRUPTED_RUN, fmu_dir, runs)
    rng = random.Random(9)
    for _ in range(runs):
        assert child.line() == "ready"
        threading.Event().wait(rng.uniform(0.02, 0.1))
        child.interrupt()
        seen.append(child.line())
    returncode, stderr = child.finish()
    assert returncode == 0, stderr[-2000:]
    assert set(seen) <= {"reraised", "host"}, seen
    assert "reraised" in seen, seen  # most land inside an FMU's doStep


# -- 2. A non-finite current command switches its motor off, and the plant says so ------------------------------

@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_command_gives_zero_torque(bad):
    P = flexjoint.PlantParameters()
    assert flexjoint.motor_torque(P, bad, 0.5) == (0.0, 0.5)
    assert flexjoint.motor_torque(P, -0.5, bad) == (-0.5, 0.0)
    assert flexjoint.motor_torque(P, bad, bad) == (0.0, 0.0)
    lifted = flexjoint.PlantParameters(i_max1=math.inf, i_max2=math.inf)  # no limit: still off, not inf
    assert flexjoint.motor_torque(lifted, bad, bad) == (0.0, 0.0)
    assert [name for name, _ in flexjoint.non_finite_commands((bad, 0.5))] == ["i_m1"]
    assert [name for name, _ in flexjoint.non_finite_commands((0.5, bad))] == ["i_m2"]
    assert flexjoint.non_finite_commands((0.5, -0.5)) == []
    assert flexjoint.outputs(P, [0.0] * 8, (bad, 0.0))[-1] == 1.0
    assert flexjoint.outputs(P, [0.0] * 8, (0.1, 0.0))[-1] == 0.0
    assert flexjoint.outputs(P, [0.0] * 8, (0.1, 0.0), faulted=True)[-1] == 1.0


def test_the_plant_fmu_turns_the_motor_off_logs_and_latches_fault(open_fmu, fmi):
    plant, reference = open_fmu("FlexJointPlant"), open_fmu("FlexJointPlant")
    assert plant.get(["fault"]) == [0.0]
    plant.set(["i_m1", "i_m2"], [math.nan, 0.7])
    reference.set(["i_m1", "i_m2"], [0.0, 0.7])  # motor 1 off
    assert plant.get(["tau_1", "tau_2", "fault"]) == [0.0, 0.7, 1.0]  # before: tau_1 = i_max = 1.2, full torque
    plant.step(0.25, 0.01)
    reference.step(0.25, 0.01)
    assert plant.get(PLANT_OUTPUTS[:-1]) == reference.get(PLANT_OUTPUTS[:-1])
    warnings = [m for m in all_messages(plant, reference) if m.startswith("[warning]")]
    assert any("i_m1 = nan" in m and "t = 0.25" in m and "motor is off" in m for m in warnings), warnings
    plant.set(["i_m1", "i_m2"], [0.3, -math.inf])
    assert plant.get(["tau_1", "tau_2", "fault"]) == [0.3, 0.0, 1.0]
    plant.step(0.26, 0.01)
    assert any("i_m2 = -inf" in m and "t = 0.26" in m for m in all_messages(plant, reference))
    plant.set(["i_m2"], [0.0])
    plant.step(0.27, 0.01)
    assert plant.get(["fault"]) == [1.0]  # latched from the first faulty step on
    assert reference.get(["fault"]) == [0.0]


def test_the_master_stops_a_run_whose_command_is_nan_as_a_plant_fault(cosim):
    """PI-PBC gains of +-1e308 overflow to inf - inf = NaN at t = 0: the run is marked at once, motor off."""
    raw = scenario("PiPbc", h_c=0.01, stop=1.0, params={"K_Pm1": 1e308, "K_Pl1": -1e308})
    raw["plant"]["parameters"] = {"dq_m1_0": 10.0, "dq_l1_0": 10.0}
    results = cosim(raw)
    assert results.diverged and results.diverged_at == 0.0
    assert results.reason == "plant.i_m1 = nan: motor off"
    last = results.table.iloc[-1]
    assert math.isnan(last["controller.i_m1"]) and last["plant.tau_1"] == 0.0 and last["plant.fault"] == 1.0


def test_a_valid_run_has_no_fault(cosim):
    table = cosim(scenario("SatPbc", h_c=0.01, stop=0.5)).table
    assert (table["plant.fault"] == 0.0).all()


# -- 3. Wrong calls are refused and leave the instance usable ----------------------------------------------------

@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("step", [0.0, -1e-3, math.nan, math.inf, -math.inf])
def test_a_step_that_is_not_finite_and_positive_is_refused_and_changes_nothing(open_fmu, fmi, model, step):
    inst = open_fmu(model)
    inst.set([inst.names("input")[0]], [0.4])
    inst.step(0.0, 0.01)
    before, outputs = serialized(inst), inst.get(inst.names("output"))
    with pytest.raises(FMICallException) as refused:
        inst.slave.doStep(0.01, step)
    assert refused.value.status == REFUSED[fmi] != FATAL
    assert any(f"the step size {step!r} must be finite and > 0" in m for m in inst.messages)
    assert serialized(inst) == before  # before: the controllers integrated backwards over a negative step
    assert inst.get(inst.names("output")) == outputs
    inst.step(0.01, 0.01)  # a valid step still works
    assert serialized(inst) != before


@pytest.mark.parametrize("friction", [0.0, 0.12])
def test_a_step_that_needs_more_internal_steps_than_max_steps_fails_and_changes_nothing(open_fmu, fmi, friction):
    """Like an ODE solver's mxstep: doStep(0, 1e6) with a current applied would work for minutes; it
    fails after max_steps internal steps instead, says how to go on, and leaves the plant as it was."""
    inst = open_fmu("FlexJointPlant", {"max_steps": 400.0, "F_s1": friction, "F_c1": friction})
    inst.set(["i_m1", "i_m2"], [0.5, 0.5])
    before, outputs = serialized(inst), inst.get(inst.names("output"))
    with pytest.raises(FMICallException) as failed:
        inst.slave.doStep(0.0, 1e6)
    assert failed.value.status == DISCARD
    assert any("doStep at t = 0.0 failed: more than max_steps = 400 internal steps in a step of 1e+06 s (at t+"
               in m and "take shorter communication steps, or raise the parameter max_steps" in m
               for m in inst.messages), inst.messages
    assert serialized(inst) == before and inst.get(inst.names("output")) == outputs
    inst.step(0.0, 0.01)  # shorter steps go on
    assert serialized(inst) != before


def test_a_non_finite_time_is_refused(open_fmu, fmi):
    inst = open_fmu("SatIntPbc")
    with pytest.raises(FMICallException) as refused:
        inst.slave.doStep(math.nan, 0.01)
    assert refused.value.status == REFUSED[fmi]
    inst.step(0.0, 0.01)


@pytest.mark.parametrize("model", ["FlexJointPlant", "SatIntPbc"])
def test_do_step_before_exit_initialization_mode_is_refused(open_fmu, fmi, model):
    inst = open_fmu(model, initialize=False)
    with pytest.raises(FMICallException) as refused:  # just instantiated
        inst.slave.doStep(0.0, 0.01)
    assert refused.value.status == REFUSED[fmi] != FATAL
    if fmi == 2:
        inst.slave.setupExperiment(None, 0.0)
        inst.slave.enterInitializationMode()
    else:
        inst.slave.enterInitializationMode(None, 0.0)
    with pytest.raises(FMICallException) as refused:  # in initialization mode
        inst.slave.doStep(0.0, 0.01)
    assert refused.value.status == REFUSED[fmi]
    assert any("call exitInitializationMode first" in m for m in inst.messages), inst.messages
    inst.slave.exitInitializationMode()
    inst.step(0.0, 0.01)


_BAD_STATES = """
    import json, math, sys
    from fmpy.fmi1 import FMICallException
    from orchestrator.cosim.instance import FmuInstance

    plant = FmuInstance(sys.argv[1], "plant")
    ctrl = FmuInstance(sys.argv[2], "ctrl")
    plant.initialize({"q_l2_0": 0.3})
    ctrl.initialize({"observer_method": "euler"})
    ctrl.set(["q_l1"], [0.2])
    plant.set(["i_m1"], [0.5])
    for inst in (plant, ctrl):
        inst.step(0.0, 0.01)

    def blob(inst):
        state = inst.get_state()
        data = bytes(inst.slave.serializeFMUState(state))
        inst.slave.freeFMUState(state)
        return data

    good = {"plant": blob(plant), "ctrl": blob(ctrl)}
    plant_state = json.loads(good["plant"])
    changed = lambda name, **values: json.dumps(dict(json.loads(good[name]), **values)).encode()
    both = (plant, ctrl)
    bad = {  # name: (bytes, the instances they are not a state of)
        "garbage": (b"garbage", both), "empty": (b"", both), "bad utf-8": (b"\\xff\\xfe", both),
        "a list": (b"[1, 2]", both), "no keys": (b"{}", both), "truncated": (good["ctrl"][:-7], both),
        "the plant's state": (good["plant"], (ctrl,)), "the controller's state": (good["ctrl"], (plant,)),
        "a NaN state": (changed("plant", x=[math.nan] * 8), (plant,)),
        "a short state": (changed("plant", x=[0.0] * 7), (plant,)),
        "a string for a number": (changed("plant", h_next="1e-3"), (plant,)),
        "an extra key": (changed("plant", extra=1.0), (plant,)),
        "a bad parameter": (changed("plant", rtol=-1.0), (plant,)),
        "a bad choice": (changed("ctrl", observer_method="trapezoid"), (ctrl,)),
    }
    failures = {}
    for name, (data, targets) in bad.items():
        for inst in targets:
            for attempt in range(2):
                before, seen = blob(inst), len(inst.messages)
                try:  # the loader tries the bytes on the instance, then puts its own state back
                    state = inst.slave.deserializeFMUState(data)
                    failures[f"{name} -> {inst.name}"] = "deSerializeFMUstate returned OK"
                    inst.slave.freeFMUState(state)
                except FMICallException as error:
                    if error.status != 3:  # fmi2Error / fmi3Error, never fatal
                        failures[f"{name} -> {inst.name}"] = f"deserialize: {error.status}"
                new = inst.messages[seen:]
                if blob(inst) != before or not any("not a serialized FMU state" in m or "refused" in m for m in new):
                    failures[f"{name} -> {inst.name}"] = new
    for inst in (plant, ctrl):
        inst.step(0.01, 0.01)  # still usable
    state = ctrl.slave.deserializeFMUState(good["ctrl"])  # a real state still restores
    ctrl.slave.setFMUState(state)
    restored = blob(ctrl) == good["ctrl"]
    plant.close()
    ctrl.close()
    print(json.dumps(dict(failures=failures, restored=restored)))
"""


def test_deserializing_bytes_that_are_not_a_state_changes_nothing(fmu_file):
    """Each bad blob, twice, on each instance: deSerializeFMUstate refuses it with fmi2Error / fmi3Error
    (never fmi2Fatal) and logs why, to that instance; the instance is unchanged and steps on, and a real
    state still restores. (Before the loader's check: OK, and setFMUstate refused it; before the glue's
    checks: fmi2Fatal, then a crash.)"""
    done = run_isolated(_BAD_STATES, fmu_file("FlexJointPlant"), fmu_file("SatIntPbc"))
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout.splitlines()[-1])
    assert summary == {"failures": {}, "restored": True}


_OVERFLOW = """
    import ctypes, json, math, sys
    from fmpy.fmi1 import FMICallException
    from orchestrator.cosim.instance import FmuInstance

    plant = FmuInstance(sys.argv[1], "plant")
    plant.initialize({"q_l1_0": 1e308, "dq_m1_0": 1e308})
    ctrl = FmuInstance(sys.argv[2], "ctrl")
    ctrl.initialize()
    result = {}

    def get(inst, refs):
        # the values and the status of one get call (fmpy raises on a status above warning and drops them)
        vr, values = (ctypes.c_uint32 * len(refs))(*refs), (ctypes.c_double * len(refs))()
        if inst.fmi3:
            status = inst.slave.dll.fmi3GetFloat64(ctypes.c_void_p(inst.slave.component), vr, ctypes.c_size_t(len(refs)),
                                                    values, ctypes.c_size_t(len(refs)))
        else:
            status = inst.slave.dll.fmi2GetReal(ctypes.c_void_p(inst.slave.component), vr, ctypes.c_size_t(len(refs)),
                                                 values)
        return list(values), status

    for inst, change in ((plant, ("i_m1", 0.0)), (ctrl, ("q_m1", 1e200))):  # 1e200: H_c = K_I/2 (q_m1 - q_ref)^2 overflows
        names = inst.names("output")
        inst.set([change[0]], [change[1]])
        one_by_one = [get(inst, inst.refs([n])) for n in names]
        together, status = get(inst, inst.refs(names))
        inst.set([change[0]], [change[1]])  # a change: all read at once, nothing kept from before
        fresh, fresh_status = get(inst, inst.refs(names))
        result[inst.name] = dict(zip(names, map(repr, together)), same=repr([v[0][0] for v in one_by_one]) == repr(together),
                                 statuses=[v[1] for v in one_by_one] + [status], fresh=repr(fresh) == repr(together),
                                 fresh_status=fresh_status)
    values, status = get(plant, [9999, plant.refs(["q_l2"])[0]])  # a value reference that does not exist: NaN
    result["unknown"] = [repr(values), status]
    try:  # and the setter skips it
        (plant.slave.setFloat64 if plant.fmi3 else plant.slave.setReal)([9999], [1.0])
        result["unknown set"] = 0
    except FMICallException as error:
        result["unknown set"] = error.status
    result["messages"] = plant.messages + ctrl.messages
    plant.close()
    ctrl.close()
    print(json.dumps(result))
"""


@pytest.fixture
def raising_pipbc(fmi, tmp_path):
    """PiPbc built from sources whose H_c squares with ``** 2``, which raises OverflowError beyond 1e154.

    The shipped equations square by products (an overflow gives inf, as the plant's H does), so no
    output of theirs raises; this build is how a test makes one output group fail."""
    sources = tmp_path / "sources" / "fmus"
    shutil.copytree(default_sources(), sources, ignore=shutil.ignore_patterns("__pycache__"))
    law = sources / "controller" / "pi_pbc.py"
    text = law.read_text()
    products = "0.5 * (K_I1 * (e1 * e1) + K_I2 * (e2 * e2))"
    assert products in text
    law.write_text(text.replace(products, "0.5 * (K_I1 * e1 ** 2 + K_I2 * e2 ** 2)"))
    return build_all(tmp_path / "built", source_dir=sources, fmi=fmi, models=["PiPbc"])["PiPbc"]


def test_outputs_that_overflow_are_read_as_defined_values(fmu_file, raising_pipbc):
    """getReal of every output after an init whose H overflows (q_l1_0 = 1e308) returns, without fmi2Fatal:
    H = inf, with a warning (fmi2Warning the first time it is seen); a controller output that cannot be
    computed is NaN, with an error (fmi2Error), and the outputs computed apart from it keep their values;
    an unknown value reference likewise. Each is logged."""
    done = run_isolated(_OVERFLOW, fmu_file("FlexJointPlant"), raising_pipbc)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.splitlines()[-1])
    plant, ctrl, messages = result["plant"], result["ctrl"], result["messages"]
    assert plant["q_l1"] == "1e+308" and plant["H"] == "inf" and plant["same"]
    # each group of outputs is computed once, by the first read of one of them: that call reports the
    # warning or the error, the later reads (one by one, then all together) do not
    assert plant["fault"] == "0.0" and plant["statuses"] == [int(n == "H") for n in PLANT_OUTPUTS] + [0]
    names = [s.name for s in MODELS["PiPbc"].output_signals]
    assert ctrl["H_c"] == "nan" and ctrl["same"]
    assert all(math.isfinite(float(ctrl[n])) for n in names if n != "H_c")  # the commands do not need H_c
    assert ctrl["statuses"] == [3 * (n == "H_c") for n in names] + [0]  # before the loader: 0; before that: 4
    # all read at once after a change: the same values, and the same group alone in error (H stays inf, seen already)
    assert plant["fresh"] and ctrl["fresh"] and (plant["fresh_status"], ctrl["fresh_status"]) == (0, 3)
    assert any("output H = inf" in m for m in messages), messages
    assert any("[error] outputs H_c at t = 0.0 cannot be computed (OverflowError" in m for m in messages), messages
    assert not any("cannot be computed" in m and "i_m1" in m for m in messages), messages  # only H_c's group failed
    assert result["unknown"] == ["[nan, 0.0]", 3] and result["unknown set"] == 3
    assert any("value reference 9999 (no such variable)" in m for m in messages), messages


def test_state_checks_name_the_problem():
    template = {"x": [0.0, 0.0], "h": 1e-3, "on": False, "method": "rk4"}
    ok = faults.checked_state({"x": [1, 2.5], "h": 2e-3, "on": True, "method": "euler"}, template, {"x"})
    assert ok == {"x": [1.0, 2.5], "h": 2e-3, "on": True, "method": "euler"} and isinstance(ok["x"][0], float)
    for state, problem in [
        ({faults.NOT_A_STATE: "why"}, "why"),
        ([1, 2], "JSON object"),
        ({"x": [0.0, 0.0], "h": 1e-3, "on": False}, "missing \\['method'\\]"),
        (dict(template, x=[0.0]), "x must be a list of 2"),
        (dict(template, x=[0.0, math.inf]), "x\\[1\\] = inf must be finite"),
        (dict(template, h="1"), "h must be a number"),
        (dict(template, h=True), "h must be a number"),
        (dict(template, on=1), "on must be true or false"),
        (dict(template, method=2), "method must be a string"),
    ]:
        with pytest.raises(faults.StateError, match=problem):
            faults.checked_state(state, template, {"x"})
    assert faults.checked_state(dict(template, h=math.nan), template, {"x"})["h"] != 0.0  # h need not be finite
    assert faults.step_problem(0.0, 1e-3) == ""
    for t, h in [(0.0, 0.0), (0.0, -1.0), (0.0, math.nan), (0.0, math.inf), (math.inf, 1e-3)]:
        assert faults.step_problem(t, h)


@pytest.mark.parametrize("model", ["SatPbc", "FlexJointPlant"])
def test_a_fixed_parameter_set_after_initialisation_is_refused(fmu_paths, model):
    """Before, setReal(K_c1, -3) after exitInitializationMode returned OK and getReal then reported -3
    while the law went on with 5. Now the value is kept and the call returns fmi2Error (the loader's)."""
    from orchestrator.cosim.instance import FmuError, FmuInstance

    name = {"SatPbc": "K_c1", "FlexJointPlant": "D_m1"}[model]
    with FmuInstance(fmu_paths[model], f"fixed-{model}") as inst:
        inst.initialize({})
        before = inst.get([name])
        with pytest.raises(FmuError, match=f"fmi2SetReal of {name} failed: fmi2SetReal failed with status 3 \\(error\\)"):
            inst.set([name], [-3.0])
        assert inst.get([name]) == before
        assert any("after initialisation refused: a fixed parameter" in m and name in m for m in inst.messages)


_INTERRUPTED_READS = """
    import importlib, math, sys, zipfile
    from pathlib import Path

    unzipped = Path(sys.argv[2])
    zipfile.ZipFile(sys.argv[1]).extractall(unzipped)
    resources = unzipped / "resources"
    sys.path.insert(0, str(resources))
    entry = importlib.import_module((resources / "slavemodule.txt").read_text().strip())
    slave_class = next(getattr(entry, n) for n in sys.argv[3:])
    code = slave_class._computed.__code__
    lines = sorted({line for _, _, line in code.co_lines() if line})

    def fresh():
        slave = slave_class(instance_name="p", resources=str(resources))
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        slave.set_real([v.value_reference for v in slave.vars.values() if v.causality.name == "input"], [0.3, -0.2])
        return slave

    outputs = [v.value_reference for v in fresh().vars.values() if v.causality.name == "output"]
    truth = fresh().get_real(outputs)
    bad = []
    for line in lines:
        for first in (outputs[:4], outputs):  # some groups, then all; all at once
            slave, armed = fresh(), [True]

            def tracer(frame, event, arg):
                if frame.f_code is code:
                    def local(frame, event, arg):
                        if event == "line" and frame.f_lineno == line and armed[0]:
                            armed[0] = False
                            raise KeyboardInterrupt
                        return local
                    return local
                return None

            sys.settrace(tracer)
            try:
                got = slave.get_real(first)  # caught: the getter reads them again, one by one
            finally:
                sys.settrace(None)
            later = slave.get_real(outputs)
            if repr(got) != repr(truth[:len(got)]) or repr(later) != repr(truth):
                bad.append((line, len(first), got, later))
    print(len(lines), bad)
"""


def test_an_interrupt_inside_an_output_computation_leaves_no_placeholder(fmu_paths, tmp_path):
    """A KeyboardInterrupt raised at each line in turn of the glue's output computation (an FMU's Python
    run outside the runtime, so that it can be raised there): the interrupted read still returns the
    right values, and so does every later read; no NaN placeholder is ever taken for a value."""
    done = run_isolated(_INTERRUPTED_READS, fmu_paths["FlexJointPlant"], tmp_path / "plant", "FlexJointPlant")
    assert done.returncode == 0, done.stderr[-2000:]
    count, bad = done.stdout.split(" ", 1)
    assert int(count) > 5 and bad.strip() == "[]", done.stdout
