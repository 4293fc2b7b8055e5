"""Bad input through the command line, in-process: exit 2, a message naming the cause, no files left behind."""
import tempfile
import zipfile
from pathlib import Path

import pytest

from fmus.plant import flexjoint
from orchestrator import cli
from orchestrator.registry import MODELS

C1 = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_c1.toml")
COLUMNS = 1 + len(flexjoint.OUTPUTS) + len(MODELS["SatPbc"].output_signals)  # of paper_c1's results table
RUN, ANALYZE, EXPORT = "run", "analyze", "export"
ALL = (RUN, ANALYZE, EXPORT)
CORRUPT_MEMBER = "resources/pythonfmu/enums.py"

# (id, --set assignments or other arguments, part of the message, the commands it is bad input for);
# {corrupt}, {no_resources} and {no_script} stand for the broken FMUs of the fixture below
CASES = [
    ("unknown key", ["--set", "stop_tim=3"], "stop_tim: unknown key (did you mean 'stop_time'?)", ALL),
    ("negative step", ["--set", "plant.step=-0.001"], "plant.step: must be > 0", ALL),
    ("huge stop_time", ["--set", "stop_time=1e308"],
     "stop_time: from start_time = 0 s to 1e+308 s is inf plant steps of 0.001 s", ALL),
    ("huge controller step", ["--set", "controller.step=1e308"],
     "controller.step: must be an integer multiple N >= 1 of plant.step = 0.001 s (got ratio inf)", ALL),
    ("stop before start", ["--set", "start_time=2", "--set", "stop_time=1"],
     "stop_time: must be > 2.0 s, the start_time (stop_time is the end time, not a duration), got 1.0 s", ALL),
    ("results too large", ["--set", "stop_time=1e9"],
     f"stop_time: the results would take 1000000000001 rows x {COLUMNS} columns x 8 bytes = "
     f"{1000000000001 * COLUMNS * 8 / 2**40:.4g} TiB, more than master.max_result_bytes = 4 GiB", (RUN,)),
    ("initial state beyond the divergence limit", ["--set", "plant.parameters.q_l1_0=1e308"],
     "plant.parameters.q_l1_0: FlexJointPlant (plant): q_l1_0 = 1e+308 rad is beyond master.divergence_limit = "
     "100 rad: the run would start diverged", ALL),
    ("CRC-corrupt FMU", ["--set", 'plant.fmu="{corrupt}"'], "Corrupt.fmu cannot be unpacked: Bad CRC-32",
     (RUN, EXPORT)),
    ("FMU without resources", ["--set", 'plant.fmu="{no_resources}"'],
     "NoResources.fmu is a PythonFMU 0.7.0 FMU without resources/slavemodule.txt, so it cannot run", (RUN, EXPORT)),
    ("FMU without its script", ["--set", 'plant.fmu="{no_script}"'],
     "NoScript.fmu is a PythonFMU 0.7.0 FMU without resources/FlexJointPlant_", (RUN,)),
    ("SSP into a folder", ["--format", "ssp"], "is a folder; an SSP export is one archive file", (EXPORT,)),
    ("connection to no component", ["--set", 'connections=["plant.q_l1 -> robot.q_l1"]'],
     "connections[0]: no component 'robot' (the components are plant, controller)", ALL),
    ("connection without an arrow", ["--set", 'connections=["plant.q_l1 to controller.q_l1"]'],
     "connections[0]: must read '<component>[.<variable>] -> <component>[.<variable>]'", ALL),
    ("computation delay of a whole step", ["--set", "controller.timing.computation_delay=1.0"],
     "controller.timing.computation_delay: must be >= 0 and < 1 (a fraction of the step), got 1.0", ALL),
    ("jitter past the next sample", ["--set", "controller.timing.computation_delay=0.5",
                                     "--set", "controller.timing.jitter=0.6"],
     "controller.timing.jitter: must be >= 0 and < 0.5", ALL),
    ("input connected twice", ["--set", 'connections=["plant -> controller", "plant.q_l2 -> controller.q_l1", '
                                        '"controller -> plant"]'],
     "controller input 'q_l1' is connected 2 times", (RUN,)),
    ("units that differ", ["--set", 'connections=["plant.tau_1 -> controller.q_l1", "plant -> controller", '
                                    '"controller -> plant"]'],
     "plant.tau_1 -> controller.q_l1: the units differ, 'N.m' and 'rad'", (RUN,)),
    ("recording nothing that exists", ["--set", 'record=["plant.q_l9"]'],
     "record[0]: plant.q_l9: FlexJointPlant.fmu has no output or input of that name", (RUN,)),
]


def _rewrite(source, target, keep=lambda name: True, stored=None):
    """Copy an FMU's members that ``keep`` accepts; ``stored`` is written uncompressed. Returns target."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if keep(info.filename):
                dst.writestr(info.filename, src.read(info),
                             zipfile.ZIP_STORED if info.filename == stored else zipfile.ZIP_DEFLATED)
    return target


@pytest.fixture(scope="session")
def broken_fmus(fmu_paths, tmp_path_factory):
    """FlexJointPlant with one member's bytes changed (its CRC no longer holds), without resources/, and
    without the entry script that resources/slavemodule.txt names."""
    folder = tmp_path_factory.mktemp("broken_fmus")
    plant = fmu_paths["FlexJointPlant"]
    corrupt = _rewrite(plant, folder / "Corrupt.fmu", stored=CORRUPT_MEMBER)
    with zipfile.ZipFile(corrupt) as archive:
        offset = archive.getinfo(CORRUPT_MEMBER).header_offset
    data = bytearray(corrupt.read_bytes())
    name_length, extra_length = (int.from_bytes(data[offset + i:offset + i + 2], "little") for i in (26, 28))
    data[offset + 30 + name_length + extra_length] ^= 0xFF  # the member's first byte
    corrupt.write_bytes(bytes(data))
    no_resources = _rewrite(plant, folder / "NoResources.fmu", keep=lambda name: not name.startswith("resources/"))
    with zipfile.ZipFile(plant) as archive:
        script = f"resources/{archive.read('resources/slavemodule.txt').decode()}.py"
    no_script = _rewrite(plant, folder / "NoScript.fmu", keep=lambda name: name != script)
    return {"corrupt": corrupt, "no_resources": no_resources, "no_script": no_script}


def _command(command, out, fmu_dir):
    return {RUN: [RUN, C1, "--out", out], ANALYZE: [ANALYZE, C1],
            EXPORT: [EXPORT, C1, "--format", "osp", "--out", out]}[command] + ["--fmus", str(fmu_dir)]


@pytest.mark.parametrize("args, message, command", [
    pytest.param(args, message, command, id=f"{command}: {name}")
    for name, args, message, commands in CASES for command in commands])
def test_bad_input_exits_2_with_the_cause_and_leaves_no_files(tmp_path, monkeypatch, capsys, fmu_dir, broken_fmus,
                                                              args, message, command):
    out, temp = tmp_path / "out", tmp_path / "temp"
    out.mkdir()
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where fmpy and flexcosim unpack FMUs
    args = [a.format(**{k: str(v) for k, v in broken_fmus.items()}) for a in args]
    code = cli.main(_command(command, str(out), fmu_dir) + args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err
    assert not list(out.iterdir()) and not list(temp.iterdir())


def test_the_broken_fmus_are_broken_as_intended(broken_fmus):
    with zipfile.ZipFile(broken_fmus["corrupt"]) as archive:
        assert archive.testzip() == CORRUPT_MEMBER
    with zipfile.ZipFile(broken_fmus["no_resources"]) as archive:
        names = archive.namelist()
    assert "modelDescription.xml" in names and not [n for n in names if n.startswith("resources/")]
