"""The README's C-host example, as a user would run it: gcc, unzip, run (nothing preloaded), compare."""
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import scenario

HOST = Path(__file__).resolve().parents[1] / "examples" / "c_host" / "host.c"
Q = ["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_c_host_runs_the_fmus_like_the_python_master(tmp_path, fmu_paths, cosim):
    binary = tmp_path / "host"
    subprocess.run(["gcc", "-O2", "-Wall", "-Werror", "-o", str(binary), str(HOST), "-ldl"], check=True)
    dirs = []
    for model in ("FlexJointPlant", "SatPbc"):
        with zipfile.ZipFile(fmu_paths[model]) as z:
            z.extractall(tmp_path / model)
        dirs.append(str(tmp_path / model))
    # nothing preloaded: the FMUs' loader finds libpython itself (before: undefined symbol: _Py_NoneStruct)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "LD_", "FLEXCOSIM"))}
    done = subprocess.run([str(binary), *dirs, "2000", "0.001"], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=120)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    rows = np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])
    assert rows.shape == (21, 5)
    ours = cosim(scenario(stop=2.0)).table
    expected = ours[ours.index % 100 == 0]
    assert np.allclose(rows[:, 0], expected["time"], rtol=0, atol=1e-12)
    assert np.abs(rows[:, 1:] - expected[Q].to_numpy()).max() <= 1e-12
    assert np.abs(rows[-1, 1:]).max() > 0.05
