"""Bad input through the command line, in-process: exit 2, a message naming the cause, no files left behind."""
import tempfile
from pathlib import Path

import pytest

from orchestrator import cli

C1 = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_c1.toml")
RUN, ANALYZE, EXPORT = "run", "analyze", "export"
ALL = (RUN, ANALYZE, EXPORT)

# (id, --set assignments or other arguments, part of the message, the commands it is bad input for)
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
     "stop_time: the results would take 1000000000001 rows x 19 columns x 8 bytes = 138.2 TiB, more than "
     "master.max_result_bytes = 4 GiB", (RUN,)),
    ("SSP into a folder", ["--format", "ssp"], "is a folder; an SSP export is one archive file", (EXPORT,)),
]


def _command(command, out, fmu_dir):
    return {RUN: [RUN, C1, "--out", out], ANALYZE: [ANALYZE, C1],
            EXPORT: [EXPORT, C1, "--format", "osp", "--out", out]}[command] + ["--fmus", str(fmu_dir)]


@pytest.mark.parametrize("args, message, command", [
    pytest.param(args, message, command, id=f"{command}: {name}")
    for name, args, message, commands in CASES for command in commands])
def test_bad_input_exits_2_with_the_cause_and_leaves_no_files(tmp_path, monkeypatch, capsys, fmu_dir, args, message,
                                                              command):
    out, temp = tmp_path / "out", tmp_path / "temp"
    out.mkdir()
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where fmpy and flexcosim unpack FMUs
    code = cli.main(_command(command, str(out), fmu_dir) + args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err
    assert not list(out.iterdir()) and not list(temp.iterdir())

