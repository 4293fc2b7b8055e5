"""FMUs that flexcosim did not make, in its master: every FMI type, start values, FMI's state machine.

The FMUs are small C ones compiled for this session (:mod:`c_fmus`; their code is in ``c_sources/``),
strict about FMI's state machine: a call out of sequence is logged and answered with an error, and
with ``C_FMU_TRACE`` set each call is written to a file, so the tests see every call the master made.
Every value is checked against what the FMU's own C code must give.
"""
import json
import logging
import os
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description

from c_fmus import FEEDTHROUGH3
from orchestrator.cosim import master, results
from orchestrator.cosim.instance import FmuError, FmuInstance
from orchestrator.cosim.scenario import ScenarioError
from orchestrator.cosim.system import open_system
from conftest import resolved_scenario
from helpers import ROOT


def component(path, step=0.1, **parameters):
    return {"fmu": str(path), "step": step, "parameters": parameters}


def simulate(raw, fmu_dir):
    resolved = resolved_scenario(raw)
    with open_system(resolved, fmu_dir) as system:
        return master.run(system, resolved.scenario)


@pytest.fixture
def trace(tmp_path, monkeypatch):
    """``calls() -> {instance: [(function, status), ...]}``: every FMI call the C FMUs got, in order."""
    path = tmp_path / "trace.txt"
    monkeypatch.setenv("C_FMU_TRACE", str(path))

    def calls():
        out = {}
        for line in path.read_text().splitlines() if path.exists() else ():
            name, function, status = line.split(" ")
            out.setdefault(name, []).append((function, int(status)))
        return out

    return calls


def functions(calls):
    return [function for function, _ in calls]


# -- 1. Every type: read, written, connected, recorded ------------------------------------------------------------

def test_a_counter_alone_counts_as_its_code_says_and_its_inputs_keep_their_start_values(c_fmus, fmu_dir, tmp_path):
    res = simulate({"name": "count", "stop_time": 0.5, "counter": component(c_fmus["Counter"], first=3)}, fmu_dir)
    table = res.table
    n = [3 + k for k in range(6)]  # first = 3, step_by (start 1) at each of the 0.1 s steps, enable (start true)
    assert table["counter.n"].tolist() == n and table["counter.n"].dtype == np.int32
    assert table["counter.odd"].tolist() == [k % 2 == 1 for k in n] and table["counter.odd"].dtype == bool
    assert table["counter.label"].tolist() == [f"n = {k}" for k in n]
    assert res.info["unconnected_inputs"] == {"counter.step_by": 1, "counter.enable": True}
    assert res.info["types"] == {"time": "Float64", "counter.n": "Int32", "counter.odd": "Boolean",
                                 "counter.label": "String"}
    results.write(res, tmp_path, "csv")
    written = json.loads((tmp_path / "count.json").read_text())
    assert written["unconnected_inputs"] == {"counter.step_by": 1, "counter.enable": True}
    assert (tmp_path / "count.csv").read_text().splitlines()[:3] == [
        "time,counter.n,counter.odd,counter.label", "0.0,3,True,n = 3", "0.1,4,False,n = 4"]


def test_every_fmi2_type_passes_between_two_feedthroughs(c_fmus, fmu_dir):
    connections = [f"a.{t}_out -> b.{t}_in" for t in ("r", "i", "b", "s")]
    res = simulate({"name": "ft2", "stop_time": 0.2, "a": component(c_fmus["Feedthrough2"]),
                    "b": component(c_fmus["Feedthrough2"], gain=3.0), "connections": connections}, fmu_dir)
    row = res.table.iloc[-1]
    # a: r = 2 * 0.5 + 1, i = 3 * 7, b = not false, s = "<a>"; b from those, its gain 3
    assert (row["a.r_out"], row["a.i_out"], row["a.b_out"], row["a.s_out"]) == (2.0, 21, True, "<a>")
    assert (row["b.r_out"], row["b.i_out"], row["b.b_out"], row["b.s_out"]) == (7.0, 63, False, "<<a>>")
    assert res.info["units"]["b.r_out"] == "m" and res.info["units"]["b.i_out"] == ""
    assert res.info["unconnected_inputs"] == {"a.r_in": 0.5, "a.i_in": 7, "a.b_in": False, "a.s_in": "a"}


def _fmi3_expected(start, passes):
    """What Feedthrough3's code gives after ``passes`` feedthroughs from ``start`` (wrapping at its width)."""
    kind, value = start.type, start.start
    for _ in range(passes):
        if kind.startswith("Float"):
            value = 2 * value + 1
        elif kind == "Boolean":
            value = not value
        elif kind == "String":
            value = f"<{value}>"
        elif kind == "Binary":
            value = value[::-1]
        else:
            bits, signed = int(kind.lstrip("UInt")), not kind.startswith("U")
            value = (value + 1) % (1 << bits)
            if signed and value >= 1 << (bits - 1):
                value -= 1 << bits
    return value


@pytest.mark.parametrize("table_format", ["csv", "parquet"])
def test_every_fmi3_type_is_connected_recorded_and_read_back_with_its_own_type(c_fmus, fmu_dir, tmp_path,
                                                                               table_format):
    inputs = [v for v in FEEDTHROUGH3.variables if v.causality == "input"]
    connections = [f"a.{v.name[:-3]}_out -> b.{v.name}" for v in inputs]
    res = simulate({"name": "ft3", "stop_time": 0.2, "a": component(c_fmus["Feedthrough3"]),
                    "b": component(c_fmus["Feedthrough3"]), "connections": connections}, fmu_dir)
    table = res.table
    for v in inputs:
        out = v.name[:-3] + "_out"
        for name, passes in ((f"a.{out}", 1), (f"b.{out}", 2)):
            assert table[name].tolist() == [_fmi3_expected(v, passes)] * 3, name
    dtypes = {c: str(table[c].dtype) for c in table if c.startswith("b.") and not c.endswith(("s_out", "x_out"))}
    assert dtypes == {"b.f64_out": "float64", "b.f32_out": "float32", "b.i8_out": "int8", "b.u8_out": "uint8",
                      "b.i16_out": "int16", "b.u16_out": "uint16", "b.i32_out": "int32", "b.u32_out": "uint32",
                      "b.i64_out": "int64", "b.u64_out": "uint64", "b.b_out": "bool"}
    assert table["b.f32_out"].iloc[0] == np.float32(4.0) and table["a.u8_out"].iloc[0] == 201
    path = results.write(res, tmp_path, table_format)
    back = results.read(path, verify=True).table
    assert back.equals(table) and back.dtypes.to_dict() == table.dtypes.to_dict()
    assert back.attrs["units"]["b.f64_out"] == "m" and back.attrs["types"]["b.x_out"] == "Binary"
    if table_format == "csv":  # bytes as hexadecimal digits
        header, first = path.read_text().splitlines()[:2]
        assert dict(zip(header.split(","), first.split(",")))["b.x_out"] == "0102ff"
    else:
        import pyarrow.parquet as pq

        schema = pq.read_schema(path)
        assert str(schema.field("b.x_out").type) == "binary" and str(schema.field("b.u64_out").type) == "uint64"
        assert schema.field("b.f64_out").metadata == {b"unit": b"m"}


def test_an_integer_drives_our_plant_through_a_conversion_and_a_foreign_real_closes_the_loop(c_fmus, fmu_dir,
                                                                                            fmu_paths):
    """counter.n (Integer) -> plant.i_m1 with convert = true; plant.q_l1 -> faulty.u, faulty.y (= u) ->
    plant.i_m2. Each row against the plant stepped here by hand with the inputs the C code gives."""
    h, steps = 0.01, 30
    raw = {"name": "mixed", "stop_time": h * steps, "plant": {"fmu": "FlexJointPlant", "step": h},
           "counter": component(c_fmus["Counter"], step=h, first=-2), "faulty": component(c_fmus["Faulty"], step=h),
           "connections": [{"from": "counter.n", "to": "plant.i_m1", "convert": True}, "plant.q_l1 -> faulty.u",
                           "faulty.y -> plant.i_m2"],
           "record": ["plant", "plant.i_m1", "plant.i_m2", "counter", "faulty"]}
    table = simulate(raw, fmu_dir).table
    assert table["plant.i_m1"].tolist() == [float(-2 + k) for k in range(steps + 1)]
    assert table["plant.i_m1"].dtype == np.float64 and table["counter.n"].dtype == np.int32
    assert (table["plant.i_m2"] == table["plant.q_l1"]).all() and (table["faulty.y"] == table["plant.q_l1"]).all()
    assert table["faulty.steps"].tolist() == list(range(steps + 1))
    with FmuInstance(fmu_paths["FlexJointPlant"], "by_hand") as plant:
        plant.initialize()
        q = []
        for k in range(steps + 1):
            q.append(plant.get(["q_l1"])[0])
            plant.set(["i_m1", "i_m2"], [float(-2 + k), q[-1]])
            if k < steps:
                plant.step(k * h, h)
    assert table["plant.q_l1"].tolist() == q
    assert abs(q[-1]) > 1e-4  # the counter's current moved the arm


def test_flexcosim_run_writes_the_typed_table_to_stdout_too(c_fmus, tmp_path):
    scenario = tmp_path / "ft3.toml"
    scenario.write_text(f'name = "ft3"\nstop_time = 0.1\n[a]\nfmu = "{c_fmus["Feedthrough3"]}"\nstep = 0.1\n')
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(scenario), "--out", "-"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    header, first, _ = done.stdout.splitlines()
    row = dict(zip(header.split(","), first.split(",")))
    assert (row["a.x_out"], row["a.u64_out"], row["a.b_out"], row["a.s_out"]) == ("ff0201", str(2 ** 63 + 6), "True",
                                                                                  "<a>")


# -- 1. Connections between types: refused, or converted where the scenario asks ----------------------------------

def _refused(raw, fmu_dir):
    with pytest.raises(ScenarioError) as refused:
        simulate(raw, fmu_dir)
    return refused.value.problems


def test_a_connection_between_types_is_refused_naming_both_ends_unless_a_conversion_is_asked(c_fmus, fmu_dir):
    def raw(connection):
        return {"name": "t", "stop_time": 0.2, "counter": component(c_fmus["Counter"]),
                "ft": component(c_fmus["Feedthrough2"]), "ft3": component(c_fmus["Feedthrough3"]),
                "connections": [connection]}

    assert _refused(raw("counter.n -> ft.r_in"), fmu_dir) == [
        "test.toml: connections[0]: counter.n -> ft.r_in: counter.n is Integer (Int32) and ft.r_in is Real "
        "(Float64); connect variables of one type, or ask for the conversion with convert = true"]
    offered = _refused(raw({"from": "counter.label", "to": "ft.r_in", "convert": True}), fmu_dir)
    assert offered[0].startswith("test.toml: connections[0]: counter.label -> ft.r_in (convert = true): "
                                 "counter.label is String and ft.r_in is Real (Float64), and no conversion between "
                                 "them is offered (convert = true converts an integer of up to 32 bits")
    # an Int64 has more digits than a Float64 holds: not offered; FMI 2.0 Real and FMI 3.0 Float64 are one type
    assert "and no conversion between them is offered" in _refused(
        raw({"from": "ft3.i64_out", "to": "ft.r_in", "convert": True}), fmu_dir)[0]
    assert _refused(raw({"from": "counter.n", "to": "ft.r_in", "convert": "yes"}), fmu_dir) == [
        "test.toml: connections[0].convert: must be true or false, got 'yes'"]
    res = simulate(raw({"from": "ft3.f32_out", "to": "ft.r_in", "convert": True}), fmu_dir)
    assert res.table["ft.r_out"].tolist() == [2.0 * (2 * 0.25 + 1) + 1] * 3  # Float32 -> Real: exact
    same = simulate(raw("ft3.f64_out -> ft.r_in"), fmu_dir)  # Float64 (FMI 3.0) -> Real (FMI 2.0), both in m
    assert same.table["ft.r_out"].tolist() == [2.0 * (2 * 0.5 + 1) + 1] * 3
    boolean = simulate(raw({"from": "counter.odd", "to": "ft.i_in", "convert": True}), fmu_dir)
    assert boolean.table["ft.i_out"].tolist() == [0, 3, 0]  # odd: false, true, false -> 3 * (0, 1, 0)


def test_units_still_have_to_agree(c_fmus, fmu_dir):
    raw = {"name": "t", "stop_time": 0.2, "plant": {"fmu": "FlexJointPlant", "step": 0.1},
           "ft": component(c_fmus["Feedthrough2"]), "connections": ["plant.q_l1 -> ft.r_in", "ft.r_out -> plant.i_m1",
                                                                   "ft.r_out -> plant.i_m2"]}
    assert _refused(raw, fmu_dir) == [
        "test.toml: connections[0]: plant.q_l1 -> ft.r_in: the units differ, 'rad' and 'm'",
        "test.toml: connections[1]: ft.r_out -> plant.i_m1: the units differ, 'm' and 'A'",
        "test.toml: connections[2]: ft.r_out -> plant.i_m2: the units differ, 'm' and 'A'"]


def test_parameters_of_other_types_are_checked_against_their_type_and_range(c_fmus, fmu_dir):
    def problems(**parameters):
        return _refused({"name": "t", "stop_time": 0.2, "counter": component(c_fmus["Counter"], **parameters)},
                        fmu_dir)

    assert problems(first=2.5) == ["test.toml: counter.parameters.first: counter: first is Integer (Int32), "
                                   "got float 2.5"]
    assert problems(first=2 ** 31) == [f"test.toml: counter.parameters.first: counter: first is Integer (Int32), "
                                       f"got int {2 ** 31}"]
    assert problems(enable=True) == ["test.toml: counter.parameters.enable: is an input, not a parameter"]


def test_values_are_checked_against_every_fmi3_type(c_fmus):
    with FmuInstance(c_fmus["Feedthrough3"], "checked") as inst:
        for name, good, bad in (("u8_in", 255, 256), ("i8_in", -128, -129), ("u64_in", 2 ** 64 - 1, -1),
                                ("f32_in", 1, True), ("b_in", False, 0), ("s_in", "", b""), ("x_in", "00ff", "0g")):
            inst.check_value(name, good)
            with pytest.raises(FmuError, match=f"checked: {name} is {inst.variables[name].type}, got"):
                inst.check_value(name, bad)
        assert inst.kinds["x_in"].python("00ff") == b"\x00\xff"


# -- 2. Unconnected inputs: start values for other tools' FMUs, an error for flexcosim's own -----------------------

def test_an_unconnected_input_of_flexcosims_own_models_stays_an_error(c_fmus, fmu_dir, fmu_paths):
    for fmu in ("SatPbc", str(fmu_paths["SatPbc"])):  # registered, or a path to its build
        problems = _refused({"name": "t", "stop_time": 0.2, "ctrl": {"fmu": fmu, "step": 0.1},
                             "counter": component(c_fmus["Counter"])}, fmu_dir)
        assert "test.toml: ctrl input 'q_l1' is not connected" in problems, problems


# -- 3. FMI's state machine on every path ---------------------------------------------------------------------

def test_the_c_fmus_refuse_a_call_out_of_sequence(c_fmus, trace):
    """So the tests below see it: terminate before initialisation is an error, logged, and then only free."""
    for name, fmi in (("Faulty", 2), ("Feedthrough3", 3)):
        from fmpy import extract
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        md = read_model_description(str(c_fmus[name]))
        messages = []
        slave = (FMU2Slave if fmi == 2 else FMU3Slave)(
            guid=md.guid, unzipDirectory=extract(str(c_fmus[name])), modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=f"early{fmi}")
        if fmi == 2:
            slave.instantiate(loggingOn=True)
        else:
            slave.instantiate(loggingOn=True, logMessage=lambda *a: messages.append(a[-1].decode()))
        with pytest.raises(FMICallException, match="status 3"):
            slave.terminate()
        with pytest.raises(FMICallException, match="status 3"):  # in error: only free, reset and the getters
            slave.enterInitializationMode()
        slave.freeInstance()
        if fmi == 3:
            assert messages[0] == "fmi3Terminate: Illegal call sequence (the instance is in state instantiated)"
    assert trace()["early2"] == [("fmi2Instantiate", 0), ("fmi2Terminate", 3), ("fmi2EnterInitializationMode", 3),
                                 ("fmi2FreeInstance", 0)]


def test_a_failing_initialisation_is_the_error_reported_and_only_initialised_instances_are_terminated(
        c_fmus, fmu_dir, trace, caplog):
    raw = {"name": "t", "stop_time": 0.2, "counter": component(c_fmus["Counter"]),
           "faulty": component(c_fmus["Faulty"], fail_init=True), "late": component(c_fmus["Counter"])}
    problems = _refused(raw, fmu_dir)
    assert problems == [
        "test.toml: faulty.fmu: Faulty.fmu refused the parameters (faulty.parameters.fail_init): faulty: "
        "initialisation failed: fmi2ExitInitializationMode returned status 3 (error): [error] "
        "fmi2ExitInitializationMode: refusing to initialise: fail_init is true"]
    calls = trace()
    assert functions(calls["counter"])[-2:] == ["fmi2Terminate", "fmi2FreeInstance"]  # it had been initialised
    assert calls["faulty"][-2:] == [("fmi2ExitInitializationMode", 3), ("fmi2FreeInstance", 0)]  # no terminate
    assert functions(calls["late"]) == ["fmi2Instantiate", "fmi2FreeInstance"]  # instantiated only
    assert all(functions(c).count("fmi2FreeInstance") == 1 for c in calls.values())
    assert [(n, f) for n, c in calls.items() for f, status in c if status] == [
        ("faulty", "fmi2ExitInitializationMode")]  # the one failure: no call out of sequence after it
    assert not caplog.records


def test_a_failure_before_initialisation_frees_every_instance_and_terminates_none(c_fmus, fmu_dir, trace):
    raw = {"name": "t", "stop_time": 0.2, "a": component(c_fmus["Faulty"]), "b": component(c_fmus["Feedthrough3"]),
           "connections": ["a.steps -> b.f64_in"]}
    assert "a.steps is Integer (Int32) and b.f64_in is Float64" in _refused(raw, fmu_dir)[0]
    assert trace() == {"a": [("fmi2Instantiate", 0), ("fmi2FreeInstance", 0)],
                       "b": [("fmi3InstantiateCoSimulation", 0), ("fmi3FreeInstance", 0)]}


def test_a_failing_step_ends_the_run_naming_it_and_the_instance_is_freed_without_terminate(c_fmus, fmu_dir, trace):
    raw = {"name": "t", "stop_time": 1.0, "faulty": component(c_fmus["Faulty"], fail_at_step=3),
           "counter": component(c_fmus["Counter"])}
    res = simulate(raw, fmu_dir)
    assert res.diverged and res.diverged_at == pytest.approx(0.4)  # the communication point it could not reach
    assert res.reason == ("faulty: doStep at t = 0.3 failed: fmi2DoStep failed with status 3 (error). ([error] "
                          "fmi2DoStep: step 3 refused: fail_at_step is 3)")
    assert res.table["faulty.steps"].tolist() == [0, 1, 2, 3]
    calls = trace()
    assert calls["faulty"][-2:] == [("fmi2DoStep", 3), ("fmi2FreeInstance", 0)]
    assert functions(calls["counter"])[-2:] == ["fmi2Terminate", "fmi2FreeInstance"]


def test_a_clean_up_error_after_a_failure_is_logged_as_such_and_does_not_replace_it(c_fmus, fmu_dir, trace,
                                                                                   caplog):
    raw = {"name": "t", "stop_time": 0.2, "first": component(c_fmus["Faulty"], fail_terminate=True),
           "second": component(c_fmus["Faulty"], fail_init=True)}
    with caplog.at_level(logging.WARNING):
        problems = _refused(raw, fmu_dir)
    assert "second: initialisation failed: fmi2ExitInitializationMode returned status 3" in problems[0]
    assert [r.getMessage() for r in caplog.records] == [
        "while cleaning up after an earlier failure (reported on its own): first: fmi2Terminate failed: "
        "fmi2Terminate failed with status 3 (error). ([error] fmi2Terminate: refusing to terminate: fail_terminate "
        "is true)"]
    calls = trace()
    assert calls["first"][-2:] == [("fmi2Terminate", 3), ("fmi2FreeInstance", 0)]
    assert calls["second"][-1] == ("fmi2FreeInstance", 0)


def test_a_failing_terminate_after_a_run_is_raised_once_everything_is_freed(c_fmus, fmu_dir, trace):
    raw = {"name": "t", "stop_time": 0.2, "first": component(c_fmus["Faulty"], fail_terminate=True),
           "second": component(c_fmus["Counter"])}
    with pytest.raises(FmuError, match="first: fmi2Terminate failed: .*refusing to terminate"):
        simulate(raw, fmu_dir)
    calls = trace()
    assert functions(calls["first"])[-2:] == ["fmi2Terminate", "fmi2FreeInstance"]
    assert functions(calls["second"])[-2:] == ["fmi2Terminate", "fmi2FreeInstance"]


def test_fmi3_failing_initialisation_is_not_terminated_either(c_fmus, fmu_dir, trace):
    raw = {"name": "t", "stop_time": 0.2, "ok": component(c_fmus["Feedthrough3"]),
           "bad": component(c_fmus["Feedthrough3"], fail_init=True)}
    problems = _refused(raw, fmu_dir)
    assert "bad: initialisation failed: fmi3ExitInitializationMode returned status 3 (error): [error] " \
           "fmi3ExitInitializationMode: refusing to initialise: fail_init is true" in problems[0]
    calls = trace()
    assert calls["bad"][-2:] == [("fmi3ExitInitializationMode", 3), ("fmi3FreeInstance", 0)]
    assert functions(calls["ok"])[-2:] == ["fmi3Terminate", "fmi3FreeInstance"]


def test_an_fmu_with_clocks_is_refused_before_it_is_instantiated(c_fmus, fmu_dir, trace):
    raw = {"name": "t", "stop_time": 0.2, "counter": component(c_fmus["Counter"]),
           "clocked": component(c_fmus["Clocked3"])}
    with pytest.raises(FmuError) as refused:
        simulate(raw, fmu_dir)
    assert str(refused.value) == (f"{c_fmus['Clocked3']} needs clocks (its clocks and clocked variables: tick), "
                                  f"which flexcosim's master does not support")
    assert trace() == {"counter": [("fmi2Instantiate", 0), ("fmi2FreeInstance", 0)]}


def test_an_export_for_other_tools_refuses_connections_of_other_types(c_fmus, fmu_dir, tmp_path):
    from orchestrator.errors import FlexcosimError
    from orchestrator.interop import export

    raw = {"name": "t", "stop_time": 0.2, "counter": component(c_fmus["Counter"]),
           "ft": component(c_fmus["Feedthrough2"]), "connections": ["counter.n -> ft.i_in"]}
    with pytest.raises(FlexcosimError, match="connections\\[0\\]: counter.n -> ft.i_in: joins Integer variables; "
                                             "flexcosim exports Real connections only"):
        export.osp(resolved_scenario(raw), tmp_path / "osp", fmu_dir)
