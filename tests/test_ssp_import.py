"""SSP archives as scenarios: export then `flexcosim run x.ssp` is bit-identical; what cannot run is exit 2."""
import hashlib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pandas as pd
import pytest
from fmpy.ssp.ssd import read_ssd

from orchestrator import cli
from orchestrator.cosim.resolve import resolve
from orchestrator.interop.sources import load
from orchestrator.interop import export
from orchestrator.interop.ssp_import import raw_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SSD = "SystemStructure.ssd"
D, V = f"{{{export.SSD_NS}}}", f"{{{export.SSV_NS}}}"


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    """The folder that archives' FMUs are extracted into."""
    monkeypatch.setenv("FLEXCOSIM_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def c1_archive(fmu_dir, tmp_path_factory):
    """paper_c1 over 0.2 s, exported as SSP."""
    resolved = resolve(load(SCENARIOS / "paper_c1.toml", ["stop_time=0.2", "master.algorithm=jacobi"]))
    return export.ssp(resolved, tmp_path_factory.mktemp("ssp") / "c1.ssp", fmu_dir)


def _rewrite(archive, target, change=None, drop=(), add=None):
    """A copy of an archive: its SSD tree passed through ``change(root)``, members dropped or added."""
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            if name in drop:
                continue
            data = src.read(name)
            if name == SSD and change:
                root = ElementTree.fromstring(data)
                change(root)
                data = ElementTree.tostring(root)
            dst.writestr(name, data)
        for name, data in (add or {}).items():
            dst.writestr(name, data)
    return target


def _csv(path):
    table = pd.read_csv(path)
    return list(table.columns), table.to_numpy()


@pytest.mark.parametrize("name, sets", [("paper_c1", []), ("enc_c1", ["controller.step=0.002"]),
                                        ("paper_c1", ["output_interval=0.01", 'record=["plant", "controller.i_m1"]'])])
def test_export_then_run_the_archive_is_bit_identical(tmp_path, fmu_dir, capsys, name, sets):
    """A gauss-seidel scenario exported as SSP runs as its jacobi master: `flexcosim run x.ssp` writes the
    CSV that `flexcosim run x.toml --set master.algorithm=jacobi` writes, bit for bit (enc_c1: three FMUs,
    the controller at 2 ms from its osp:StepSizeHint)."""
    toml, archive, fmus = str(SCENARIOS / f"{name}.toml"), str(tmp_path / f"{name}.ssp"), ["--fmus", str(fmu_dir)]
    sets = [a for s in ["stop_time=0.2", *sets] for a in ("--set", s)]
    assert cli.main(["export", toml, *sets, "--format", "ssp", "--out", archive, *fmus]) == 0
    printed = capsys.readouterr().out
    assert "runs as master.algorithm = 'jacobi'" in printed and "fmpy's simulate_ssp applies none" in printed
    assert cli.main(["run", archive, "--out", str(tmp_path / "ssp"), *fmus]) == 0
    assert cli.main(["run", toml, *sets, "--set", "master.algorithm=jacobi", "--out", str(tmp_path / "toml"),
                     *fmus]) == 0
    (columns, theirs), (ours_columns, ours) = _csv(tmp_path / "ssp" / f"{name}.csv"), _csv(tmp_path / "toml" /
                                                                                            f"{name}.csv")
    assert columns == ours_columns and len(ours) == (21 if "output_interval=0.01" in sets else 201)
    assert np.array_equal(theirs, ours)
    assert np.ptp(ours[:, columns.index("plant.q_l1")]) > 1e-3  # the robot moved


@pytest.mark.parametrize("fmt, consumer, refusal", [
    ("ssp", "fmpy", "--format ssp --for fmpy: refused, as fmpy's simulate_ssp applies none of an SSD's parameter "
                    "bindings"),
    ("osp", "fmpy", "--format osp --for fmpy: refused, as fmpy does not read an OSP system"),
    ("osp", "flexcosim", "--format osp --for flexcosim: refused, as flexcosim does not read an OSP system; export "
                         "--format ssp"),
    ("ssp", "cosim", "--for 'cosim': unknown; expected one of flexcosim, libcosim, fmpy"),
    ("ssp", "libcosim", None), ("osp", "libcosim", None), ("ssp", "flexcosim", None)])
def test_an_export_for_a_tool_that_would_not_run_it_as_the_scenario_is_refused(tmp_path, fmu_dir, capsys, fmt,
                                                                               consumer, refusal):
    out = tmp_path / ("c2.ssp" if fmt == "ssp" else "c2")
    code = cli.main(["export", str(SCENARIOS / "paper_c2.toml"), "--format", fmt, "--for", consumer, "--out", str(out),
                     "--fmus", str(fmu_dir)])
    printed = capsys.readouterr()
    if refusal:
        assert code == 2 and refusal in printed.err and not out.exists()
    else:  # meant for a tool that applies the archive's values: no warning about fmpy's
        assert code == 0 and out.exists() and "fmpy" not in printed.out


def test_the_archive_reads_as_the_scenario_it_came_from(c1_archive, fmu_dir, cache):
    """Its components are the archive's FMUs (foreign files, the bytes that were built), with the steps,
    parameter values and times of the scenario; --set works on it as on a TOML file."""
    original = resolve(load(SCENARIOS / "paper_c1.toml", ["stop_time=0.2", "master.algorithm=jacobi"]))
    scenario = load(c1_archive, ["controller.parameters.K_c1=7.0"])
    assert scenario.source == str(c1_archive) and scenario.names == ("plant", "controller")
    assert (scenario.name, scenario.start_time, scenario.stop_time, scenario.algorithm) == (
        "paper_c1", 0.0, 0.2, "jacobi")
    for name in scenario.names:
        path = Path(scenario.component(name).fmu)
        built = fmu_dir / f"{original.scenario.component(name).fmu}.fmu"
        assert path.parent.parent == cache / "ssp" and path.name == built.name
        assert hashlib.sha256(path.read_bytes()).hexdigest() == hashlib.sha256(built.read_bytes()).hexdigest()
        assert scenario.component(name).step == original.scenario.component(name).step
    expected = dict(original.component("controller").values, K_c1=7.0)
    assert scenario.component("controller").parameters == expected
    assert all(type(v) is type(expected[k]) for k, v in scenario.component("controller").parameters.items())


def _to_ssv(root):
    """The controller's inline parameter set moved into resources/controller.ssv."""
    binding = next(c for c in root.iter(f"{D}Component") if c.get("name") == "controller").find(
        f"{D}ParameterBindings/{D}ParameterBinding")
    binding.remove(binding.find(f"{D}ParameterValues"))
    binding.set("source", "resources/controller.ssv")


def test_parameter_bindings_from_an_ssv_and_from_the_system(c1_archive, tmp_path):
    """A binding's .ssv file reads as its inline set; a binding of the system names <component>.<variable>
    and takes precedence over the component's own (SSP 1.0)."""
    with zipfile.ZipFile(c1_archive) as z:
        ssd = ElementTree.fromstring(z.read(SSD))
    inline = next(c for c in ssd.iter(f"{D}Component") if c.get("name") == "controller").find(
        f".//{V}ParameterSet")
    ssv = _rewrite(c1_archive, tmp_path / "ssv.ssp", _to_ssv, add={"resources/controller.ssv":
                                                                    ElementTree.tostring(inline)})
    assert raw_scenario(ssv) == raw_scenario(c1_archive)

    def system_binding(root):
        system = root.find(f"{D}System")
        bindings = ElementTree.Element(f"{D}ParameterBindings")
        values = ElementTree.SubElement(ElementTree.SubElement(bindings, f"{D}ParameterBinding"),
                                        f"{D}ParameterValues")
        pset = ElementTree.SubElement(values, f"{V}ParameterSet", {"version": "1.0", "name": "system"})
        parameter = ElementTree.SubElement(ElementTree.SubElement(pset, f"{V}Parameters"), f"{V}Parameter",
                                           {"name": "controller.K_c1"})
        ElementTree.SubElement(parameter, f"{V}Real", {"value": "7.5"})
        system.insert(list(system).index(system.find(f"{D}Elements")), bindings)

    system = _rewrite(c1_archive, tmp_path / "system.ssp", system_binding)
    for archive in (ssv, system):
        read_ssd(str(archive), validate=True)  # still SSP 1.0
    raw = raw_scenario(system)
    assert raw["controller"]["parameters"] == dict(raw_scenario(c1_archive)["controller"]["parameters"], K_c1=7.5)


def _component(root, name):
    return next(c for c in root.iter(f"{D}Component") if c.get("name") == name)


def _add(parent_path, tag):
    """A change that appends an element ``tag`` to the first element at ``parent_path``."""
    return lambda root: ElementTree.SubElement(root.find(parent_path), tag)


def _command_connector(root):
    """The connection controller.i_m1 -> plant.i_m1 made to end at plant.i_m9, which plant does not declare."""
    connection = next(c for c in root.iter(f"{D}Connection") if c.get("endConnector") == "i_m1")
    connection.set("endConnector", "i_m9")


def _declared_but_absent(root):
    """plant.i_m1 renamed i_m9 in the SSD, connector and connection alike: the FMU has no such variable."""
    _command_connector(root)
    next(c for c in _component(root, "plant").iter(f"{D}Connector") if c.get("name") == "i_m1").set("name", "i_m9")


def _unknown_parameter(root):
    next(p for p in _component(root, "controller").iter(f"{V}Parameter") if p.get("name") == "K_c1").set(
        "name", "K_c9")


def _not_a_number(root):
    next(p for p in _component(root, "controller").iter(f"{V}Parameter") if p.get("name") == "K_c1")[0].set(
        "value", "fast")


def _no_steps(root):
    for parent in root.iter():
        for annotations in parent.findall(f"{D}Annotations"):
            parent.remove(annotations)


BAD = [  # (id, change of the SSD, members dropped, part of the message)
    ("no SSD", None, (SSD,), "SystemStructure.ssd: is missing"),
    ("signal dictionaries", _add(f"{D}System", f"{D}SignalDictionaries"), (),
     "SystemStructure.ssd: System 'paper_c1'/SignalDictionaries: flexcosim cannot run this element"),
    ("nested system", _add(f"{D}System/{D}Elements", f"{D}System"), (),
     "System 'paper_c1'/Elements/System: flexcosim cannot run this element"),
    ("connection transformation", _add(f"{D}System/{D}Connections/{D}Connection", f"{D}LinearTransformation"),
     (), "/LinearTransformation: flexcosim cannot run this element"),
    ("parameter mapping", _add(f".//{D}ParameterBinding", f"{D}ParameterMapping"), (),
     "/ParameterBinding[1]/ParameterMapping: flexcosim cannot run this element"),
    ("FMU missing", None, ("resources/SatPbc.fmu",),
     ("SystemStructure.ssd: Component 'controller': source 'resources/SatPbc.fmu': the archive has no "
      "resources/SatPbc.fmu")),
    ("undeclared connector", _command_connector, (),
     ("SystemStructure.ssd: Connection[1] controller.i_m1 -> plant.i_m9: component 'plant' declares no "
      "connector 'i_m9'")),
    ("variable the FMU lacks", _declared_but_absent, (),
     "connections[0]: controller.i_m1 -> plant.i_m9: plant.i_m9: FlexJointPlant.fmu has no such variable"),
    ("parameter the FMU lacks", _unknown_parameter, (), "controller.parameters.K_c9:"),
    ("no step", _no_steps, (), "plant.step: is required"),
    ("parameter value of the wrong type", _not_a_number, (),
     "Component 'controller'/ParameterBinding[1]/Parameter[@name='K_c1']: value 'fast' is not an ssv:Real"),
]


@pytest.mark.parametrize("change, drop, message", [pytest.param(c, d, m, id=i) for i, c, d, m in BAD])
def test_an_archive_flexcosim_cannot_run_exits_2_naming_it_and_the_element(c1_archive, tmp_path, fmu_dir, capsys,
                                                                           change, drop, message):
    archive = _rewrite(c1_archive, tmp_path / "bad.ssp", change, drop)
    out = tmp_path / "out"
    code = cli.main(["run", str(archive), "--out", str(out), "--fmus", str(fmu_dir)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"{archive}: " in err and message in err and "Traceback" not in err
    assert not out.exists() or not list(out.iterdir())


def _corrupt(archive, target, member):
    """A copy of an archive whose member's deflate data is damaged, so that reading it raises zlib.error."""
    import zlib

    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name))
    data = bytearray(target.read_bytes())
    with zipfile.ZipFile(target) as z:
        info = z.getinfo(member)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for k in range(start + 8, start + info.compress_size):  # flip bytes until the stream itself is broken
        data[k] ^= 0xFF
        target.write_bytes(data)
        try:
            with zipfile.ZipFile(target) as z:
                z.read(member)
        except zlib.error:
            return target
        except zipfile.BadZipFile:  # a CRC mismatch: damage more
            continue
    raise AssertionError("no corruption of the deflate stream found")


@pytest.mark.parametrize("member, message", [(SSD, "SystemStructure.ssd: cannot read SystemStructure.ssd: "),
                                             ("resources/SatPbc.fmu", "resources/SatPbc.fmu: cannot extract it: ")])
def test_an_archive_with_a_damaged_member_exits_2_naming_it(c1_archive, tmp_path, capsys, member, message):
    archive = _corrupt(c1_archive, tmp_path / "damaged.ssp", member)
    assert cli.main(["run", str(archive), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{archive}: {message}" in err and "Traceback" not in err


def test_a_file_named_ssp_that_is_no_zip_exits_2(tmp_path, capsys):
    archive = tmp_path / "c1.ssp"
    archive.write_text('name = "paper_c1"\n')
    assert cli.main(["run", str(archive), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{archive}: not a readable SSP archive (a zip file)" in err and "Traceback" not in err


def _tampered_fmu(fmu, target):
    """A copy of a built FMU whose control law's source differs by one comment line (its digest entry kept)."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, data + b"# changed\n" if name.endswith("controller/sat_pbc.py") else data)
    return target


def test_an_fmu_is_taken_as_its_model_only_if_it_is_a_build_of_the_installed_sources(fmu_dir, tmp_path):
    from orchestrator.fmu.bundle import own_model

    assert own_model(fmu_dir / "SatPbc.fmu") == "SatPbc" and own_model(fmu_dir / "FlexJointPlant.fmu") == \
        "FlexJointPlant"
    assert own_model(_tampered_fmu(fmu_dir / "SatPbc.fmu", tmp_path / "SatPbc.fmu")) is None
    assert own_model(tmp_path / "missing.fmu") is None


def test_analyze_takes_an_archive_of_flexcosims_fmus_as_their_models(c1_archive, tmp_path, fmu_dir, capsys):
    """The analysis reads the models' equations: the exported archive analyses as the scenario it came from
    (as its jacobi master); an archive whose controller FMU was changed is refused, naming it."""
    import json

    assert cli.main(["analyze", str(c1_archive), "--json"]) == 0
    ours = json.loads(capsys.readouterr().out)
    assert cli.main(["analyze", str(SCENARIOS / "paper_c1.toml"), "--set", "stop_time=0.2", "--set",
                     "master.algorithm=jacobi", "--json"]) == 0
    assert ours == json.loads(capsys.readouterr().out) and ours["model"] == "SatPbc"

    changed = _tampered_fmu(fmu_dir / "SatPbc.fmu", tmp_path / "changed.fmu").read_bytes()
    member = next(n for n in zipfile.ZipFile(c1_archive).namelist() if n.endswith("SatPbc.fmu"))
    archive = _rewrite(c1_archive, tmp_path / "changed.ssp", drop={member}, add={member: changed})
    assert cli.main(["analyze", str(archive)]) == 2
    assert "the analysis needs the components plant and controller of flexcosim's own models" in \
        capsys.readouterr().err


def test_a_sweep_of_an_archive_resumes_whatever_the_cache_folder(c1_archive, tmp_path, fmu_dir, monkeypatch):
    """The archive's FMUs are extracted under the cache folder; what names a run is their bytes, not that path."""
    import concurrent.futures

    from orchestrator.cosim.scenario import validate
    from orchestrator.studies import sweeps

    def study():
        raw = dict(raw_scenario(c1_archive), sweep={"controller.step": [0.001, 0.002]})
        return validate(raw, str(c1_archive))

    out, log = tmp_path / "out", []
    with concurrent.futures.ThreadPoolExecutor(1) as threads:
        sweeps.sweep(study(), out, fmu_dir, executor=threads, log=lambda line: None)
        monkeypatch.setenv("FLEXCOSIM_CACHE", str(tmp_path / "another cache"))
        again = study()
        assert again.component("plant").fmu.startswith(str(tmp_path / "another cache"))
        sweeps.sweep(again, out, fmu_dir, executor=threads, log=log.append)
    assert log[-1].endswith(": 2 runs, 2 already finished, 0 to run")



def test_analyze_of_a_missing_fmu_file_names_it(tmp_path, capsys):
    """Not "the analysis needs flexcosim's own models": the file is not there at all."""
    path = tmp_path / "missing.toml"
    path.write_text('name = "m"\nstop_time = 1.0\n[plant]\nfmu = "FlexJointPlant"\nstep = 0.001\n'
                    '[controller]\nfmu = "nope/SatPbc.fmu"\nstep = 0.001\n')
    assert cli.main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: controller.fmu: FMU file not found: {tmp_path / 'nope' / 'SatPbc.fmu'}" in err
