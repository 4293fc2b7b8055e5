"""Foreign masters: libcosim runs the exported OSP system, fmpy reads and runs the SSP archive."""
import copy
import types
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd

from orchestrator import api
from orchestrator.cosim import master
from orchestrator.cosim.instance import FmuInstance
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.scenario import load, validate
from orchestrator.cosim.system import open_system
from orchestrator.errors import FlexcosimError
from orchestrator.interop import export, osp_run

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
Q = ["q_l1", "q_l2", "q_m1", "q_m2"]
U = ["controller.i_m1", "controller.i_m2"]


def jacobi_run(resolved, fmu_dir):
    with open_system(resolved, fmu_dir) as system:
        return master.run(system, resolved.scenario).table


@pytest.mark.parametrize("name", ["paper_c1", "paper_int"])
@pytest.mark.parametrize("h_c", [0.001, 0.01])
def test_libcosim_runs_the_osp_export_like_the_jacobi_master(tmp_path, fmu_dir, name, h_c):
    """libcosim's multi-rate fixed-step algorithm is flexcosim's jacobi: u_k = g(q(t_{k-1}), x_c(t_k))."""
    resolved = resolve(load(SCENARIOS / f"{name}.toml", [f"controller.step={h_c}", "master.algorithm=jacobi",
                                                         "stop_time=2"]))
    scenario = resolved.scenario
    xml = export.osp(resolved, tmp_path, fmu_dir)
    theirs = osp_run.run(xml, scenario.stop_time, scenario.base_step, {"plant": Q, "controller": ["i_m1", "i_m2"]})
    ours = jacobi_run(resolved, fmu_dir)
    assert len(theirs) == len(ours) == scenario.base_steps + 1
    dq = np.abs(theirs[[f"plant.{q}" for q in Q]].to_numpy() - ours[[f"plant.{q}" for q in Q]].to_numpy()).max()
    print(f"{name} at h_c = {h_c}: max |dq| = {dq:.3e} rad")
    assert dq <= 1e-9
    # libcosim's observer shows no controller output before the first step (row 0); from then on the
    # commands are the ones flexcosim applies, to rounding
    assert np.allclose(theirs[U].to_numpy()[1:], ours[U].to_numpy()[1:], rtol=0, atol=1e-12)
    assert np.all(theirs[U].to_numpy()[0] == 0.0)


def _compare_three(theirs, ours):
    """Max |difference| of the plant angles and of the encoder outputs; asserts the commands agree too."""
    assert len(theirs) == len(ours)
    angles, measured = [f"plant.{q}" for q in Q], [f"encoder.{q}" for q in Q]
    dq = np.abs(theirs[angles].to_numpy() - ours[angles].to_numpy()).max()
    dy = np.abs(theirs[measured].to_numpy() - ours[measured].to_numpy()).max()
    assert np.allclose(theirs[U].to_numpy()[1:], ours[U].to_numpy()[1:], rtol=0, atol=1e-12)
    assert np.all(theirs[U].to_numpy()[0] == 0.0)  # libcosim shows no command before the first step
    return dq, dy


THREE = {"plant": Q, "encoder": Q, "controller": ["i_m1", "i_m2"]}


@pytest.mark.parametrize("h_c", [0.001, 0.002])
def test_libcosim_runs_the_three_fmu_osp_export_like_the_jacobi_master(tmp_path, fmu_dir, h_c):
    """Plant, 4096-count encoder and controller (enc_c1): libcosim equals flexcosim's jacobi, also with the
    controller stepping every second base step (stepSize = 2 ms in the OSP file, the others at 1 ms)."""
    scenario = api.load(SCENARIOS / "enc_c1.toml", {"master.algorithm": "jacobi", "stop_time": 2.0,
                                                     "controller.step": h_c})
    xml = export.osp(resolve(scenario), tmp_path, fmu_dir)
    steps = {s.get("name"): s.get("stepSize") for s in ElementTree.parse(xml).iter(f"{{{export.OSP_NS}}}Simulator")}
    assert steps == {"plant": None, "encoder": None, "controller": None if h_c == 0.001 else "0.002"}
    theirs = osp_run.run(xml, scenario.stop_time, scenario.base_step, THREE)
    ours = api.run(scenario, fmu_dir=fmu_dir).table
    assert len(ours) == scenario.base_steps + 1
    dq, dy = _compare_three(theirs, ours)
    print(f"enc_c1 at h_c = {h_c}: max |dq| = {dq:.3e} rad, max |dy| = {dy:.3e} rad")
    assert dq <= 1e-9 and dy <= 1e-9
    counts = theirs["encoder.q_l1"].to_numpy() / (2 * np.pi / 4096)  # from q_start = 0, whole counts of 4096/rev
    assert np.ptp(counts) > 50 and np.abs(counts - np.round(counts)).max() < 1e-6


def test_libcosim_keeps_the_last_step_that_flexcosim_shortens(tmp_path, fmu_dir):
    """A 3 ms controller over 0.5 s: flexcosim shortens its last step to end at stop_time and records the
    commands it gives there; libcosim keeps the full step, so its last row still shows those of 0.498 s."""
    scenario = api.load(SCENARIOS / "enc_c1.toml", {"master.algorithm": "jacobi", "stop_time": 0.5,
                                                     "controller.step": 0.003})
    xml = export.osp(resolve(scenario), tmp_path, fmu_dir)
    theirs = osp_run.run(xml, scenario.stop_time, scenario.base_step, THREE)
    ours = api.run(scenario, fmu_dir=fmu_dir).table
    dq, dy = _compare_three(theirs[:-1], ours[:-1])
    assert dq <= 1e-9 and dy <= 1e-9
    last = [f"plant.{q}" for q in Q] + [f"encoder.{q}" for q in Q]
    assert np.abs(theirs[last].to_numpy()[-1] - ours[last].to_numpy()[-1]).max() <= 1e-9
    assert np.array_equal(theirs[U].to_numpy()[-1], theirs[U].to_numpy()[-3])  # t = 0.498 s
    assert np.array_equal(ours[U].to_numpy()[-3], ours[U].to_numpy()[-2])
    assert np.abs(ours[U].to_numpy()[-1] - ours[U].to_numpy()[-2]).min() > 1e-6


def test_libcosim_runs_the_ssp_export_with_its_step_annotations(tmp_path, fmu_dir):
    """The SSD gives the steps as OSP annotations; libcosim's SSP reader takes them, and the parameter
    bindings (enc_c2's gains), and runs the controller at 2 ms like flexcosim's jacobi."""
    scenario = api.load(SCENARIOS / "enc_c2.toml", {"master.algorithm": "jacobi", "stop_time": 1.0,
                                                     "controller.step": 0.002})
    archive = export.ssp(resolve(scenario), tmp_path / "c2.ssp", fmu_dir)
    with zipfile.ZipFile(archive) as z:
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    hints = {c.get("name"): c.find(f".//{{{export.OSP_SSP_NS}}}StepSizeHint").get("value")
             for c in ssd.iter(f"{{{export.SSD_NS}}}Component")}
    assert hints == {"plant": "0.001", "encoder": "0.001", "controller": "0.002"}
    assert ssd.find(f".//{{{export.OSP_SSP_NS}}}FixedStepAlgorithm").get("baseStepSize") == "0.001"
    theirs = osp_run.run(archive, scenario.stop_time, scenario.base_step, THREE)
    ours = api.run(scenario, fmu_dir=fmu_dir).table
    dq, dy = _compare_three(theirs, ours)
    print(f"enc_c2 from the SSP, h_c = 2 ms: max |dq| = {dq:.3e} rad, max |dy| = {dy:.3e} rad")
    assert dq <= 1e-9 and dy <= 1e-9


def test_ssp_export_validates_and_reads_back(tmp_path, fmu_dir):
    # with what a run records: flexcosim's fc:Recording annotation beside OSP's, still valid SSP 1.0
    resolved = resolve(load(SCENARIOS / "enc_c2.toml", ["output_interval=0.01", 'record=["plant"]']))
    archive = export.ssp(resolved, tmp_path / "c2.ssp", fmu_dir)
    ssd = read_ssd(str(archive), validate=True)  # against the SSP 1.0 schemas that fmpy ships
    assert b'<fc:Recording outputInterval="0.01">' in zipfile.ZipFile(archive).read("SystemStructure.ssd")
    components = {c.name: c for c in ssd.system.elements}
    assert {n: c.source for n, c in components.items()} == {"plant": "resources/FlexJointPlant.fmu",
                                                            "encoder": "resources/Encoder.fmu",
                                                            "controller": "resources/SatPbc.fmu"}
    assert {(c.name, c.kind) for c in components["encoder"].connectors} >= {("q_l1_true", "input"), ("q_l1", "output")}
    assert {(c.name, c.kind) for c in components["controller"].connectors} >= {("q_l1", "input"), ("i_m1", "output")}
    links = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    # "encoder -> controller" and "controller -> plant" are expanded to one connection per variable
    assert links == ({("plant", q, "encoder", f"{q}_true") for q in Q} | {("encoder", q, "controller", q) for q in Q}
                     | {("controller", f"i_m{i}", "plant", f"i_m{i}") for i in (1, 2)})
    params = {c: {p.name: p.value for b in components[c].parameterBindings for s in b.parameterValues
                  for p in s.parameters} for c in ("encoder", "controller")}
    assert {k: params["controller"][k] for k in ("alpha_l1", "alpha_m2", "R_cl2", "observer_method")} == {
        "alpha_l1": "0.2", "alpha_m2": "1.0", "R_cl2": "40.0", "observer_method": "rk4"}
    assert params["encoder"] == {f"counts_{q}": "4096.0" for q in Q}
    with zipfile.ZipFile(archive) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/Encoder.fmu",
                                        "resources/FlexJointPlant.fmu", "resources/SatPbc.fmu"]


def test_exports_refuse_delays_and_sampler_timing(tmp_path, fmu_dir):
    """Neither format can delay a connection or time a sampler: both exports refuse, naming each, and write nothing."""
    raw = copy.deepcopy(load(SCENARIOS / "enc_c1.toml").raw)
    raw["connections"][4] = {"from": "encoder", "to": "controller", "delay_steps": 2}
    raw["master"]["delay_steps"] = 1  # the connections from controller
    raw["controller"]["timing"] = {"computation_delay": 0.5}
    resolved = resolve(validate(raw, "enc.toml"))
    for write, out in ((export.osp, tmp_path / "osp"), (export.ssp, tmp_path / "enc.ssp")):
        with pytest.raises(FlexcosimError) as error:
            write(resolved, out, fmu_dir)
        message = str(error.value)
        assert "enc.toml: controller.timing: computation_delay = 0.5: OSP and SSP systems cannot express" in message
        for q in Q:
            assert f"enc.toml: connections[4]: encoder.{q} -> controller.{q} (delay_steps = 2): OSP and SSP" in message
        for i in (1, 2):
            assert f"controller.i_m{i} -> plant.i_m{i} (delay_steps = 1): OSP and SSP systems cannot express a " \
                   f"delay (master.delay_steps = 1 delays" in message
        assert "plant.q_l1 -> encoder" not in message
        assert not out.exists()


def test_exports_write_the_start_and_stop_time_and_ieee_values(tmp_path, fmu_dir):
    """stop_time is the end time in both formats, and an infinite parameter is the xs:double INF."""
    sets = ["start_time=1", "stop_time=2", "plant.parameters.i_max1=inf"]
    resolved = resolve(load(SCENARIOS / "paper_c1.toml", sets))
    osp = ElementTree.parse(export.osp(resolved, tmp_path / "osp", fmu_dir)).getroot()
    assert osp.findtext(f"{{{export.OSP_NS}}}StartTime") == "1.0"
    archive = export.ssp(resolved, tmp_path / "c1.ssp", fmu_dir)
    read_ssd(str(archive), validate=True)
    with zipfile.ZipFile(archive) as z:
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    experiment = ssd.find(f"{{{export.SSD_NS}}}DefaultExperiment").attrib
    assert (experiment["startTime"], experiment["stopTime"]) == ("1.0", "2.0")
    values = {p.get("name"): p[0].get("value") for p in ssd.iter(f"{{{export.SSV_NS}}}Parameter")}
    assert values["i_max1"] == "INF"
    assert not list(tmp_path.glob("*.part")) and not list(tmp_path.glob(".*"))


def _parameter_set(archive):
    """The SSD's parameter values in the form fmpy's simulate_ssp applies (component-prefixed, no Strings)."""
    ssd = read_ssd(str(archive))
    parameters = [types.SimpleNamespace(name=f"{c.name}.{p.name}", value=float(p.value))
                  for c in ssd.system.elements for b in c.parameterBindings for s in b.parameterValues
                  for p in s.parameters if p.type == "Real"]
    return types.SimpleNamespace(parameters=parameters)


@pytest.mark.parametrize("name", ["paper_c2", "enc_c2"])
def test_fmpy_simulate_ssp_is_jacobi_from_zero_connectors(tmp_path, fmu_dir, name):
    """simulate_ssp starts every connector at 0 instead of the initial outputs. Where those are 0 (set
    point q* = 0, robot at rest there, a push on link 1), it runs exactly as flexcosim's jacobi, with or
    without the encoder between plant and controller."""
    sets = ["master.algorithm=jacobi", "stop_time=2", "controller.parameters.q_ref1=0.0",
            "controller.parameters.q_ref2=0.0", "plant.parameters.dq_l1_0=0.5"]
    resolved = resolve(load(SCENARIOS / f"{name}.toml", sets))
    archive = export.ssp(resolved, tmp_path / "push.ssp", fmu_dir)
    theirs = simulate_ssp(str(archive), stop_time=2.0, step_size=1e-3, parameter_set=_parameter_set(archive))
    ours = jacobi_run(resolved, fmu_dir)
    # fmpy labels each row with its step's start time but records the values at its end, and it adds the
    # step to the time (2000 additions of 1e-3 stay below 2.0, so it takes one step more than asked)
    assert len(theirs) == 2001 and theirs["time"][-1] < 2.0
    q_theirs = np.column_stack([theirs[f"plant.{q}"] for q in Q])[:2000]
    q_ours = ours[[f"plant.{q}" for q in Q]].to_numpy()[1:]
    assert np.abs(q_ours).max() > 0.05
    assert np.abs(q_theirs - q_ours).max() <= 1e-12


def test_fmpy_simulate_ssp_differs_by_the_first_command_alone(tmp_path, fmu_dir):
    """For paper_c1 the plant gets 0 instead of u_0 over the first step: after that step the angles differ
    by exactly the one-step response of the plant to u_0 from rest."""
    resolved = resolve(load(SCENARIOS / "paper_c1.toml", ["master.algorithm=jacobi", "stop_time=0.01"]))
    scenario = resolved.scenario
    archive = export.ssp(resolved, tmp_path / "c1.ssp", fmu_dir)
    theirs = simulate_ssp(str(archive), stop_time=0.01, step_size=1e-3, parameter_set=_parameter_set(archive))
    ours = jacobi_run(resolved, fmu_dir)
    u_0 = list(ours[["controller.i_m1", "controller.i_m2"]].iloc[0])
    with FmuInstance(scenario.fmu_path("plant", fmu_dir), "alone") as plant:
        plant.initialize()
        plant.set(["i_m1", "i_m2"], u_0)
        plant.step(0.0, 1e-3)
        response = np.array(plant.get(Q))
    first = np.array([theirs[f"plant.{q}"][0] for q in Q])
    assert np.allclose(list(ours[[f"plant.{q}" for q in Q]].iloc[1]) - first, response, rtol=1e-12, atol=1e-16)
    assert np.abs(response).max() > 1e-6


def test_fmpy_simulate_ssp_applies_no_parameter_binding_of_the_ssd(tmp_path, fmu_dir):
    """fmpy reads the SSD's bindings (read_ssd) but simulate_ssp sets only its parameter_set argument: the
    exported paper_c2 run without it is bit for bit the run with an empty set, and its commands are those of
    the FMUs' defaults (SatPbc's are case C1), not C2's. Hence the SSP export's warning (export.note).
    fmpy's first command comes from connectors started at 0, which here equal q(0) = 0, so it is
    flexcosim's jacobi u_1 = g(q(t_0), x_c(t_1)) exactly (rows: fmpy's k is flexcosim's k + 1)."""
    sets = ["master.algorithm=jacobi", "stop_time=0.01"]
    c2 = resolve(load(SCENARIOS / "paper_c2.toml", sets))
    archive = export.ssp(c2, tmp_path / "c2.ssp", fmu_dir)

    def fmpy(**given):
        return simulate_ssp(str(archive), stop_time=0.01, step_size=1e-3, **given)

    alone, empty = fmpy(), fmpy(parameter_set=types.SimpleNamespace(parameters=[]))
    bound = fmpy(parameter_set=_parameter_set(archive))
    assert alone.dtype == empty.dtype and all(np.array_equal(alone[n], empty[n]) for n in alone.dtype.names)
    ours = {name: jacobi_run(resolve(load(SCENARIOS / f"{name}.toml", sets)), fmu_dir)[U].to_numpy()[1]
            for name in ("paper_c1", "paper_c2")}
    assert np.abs(ours["paper_c1"] - ours["paper_c2"]).min() > 1e-3
    for table, name in ((bound, "paper_c2"), (alone, "paper_c1")):
        assert np.array_equal([table[column][0] for column in U], ours[name])
