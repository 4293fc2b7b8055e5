"""The C-host example of docs/other-tools.md, as a user would run it: gcc, unzip, run (nothing preloaded), compare."""
import shutil
import subprocess

import numpy as np
import pytest

from conftest import scenario
from helpers import c_host
Q = ["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_c_host_runs_the_fmus_like_the_python_master(tmp_path, fmu_paths, cosim):
    # nothing preloaded: the FMUs' loader finds libpython itself (before: undefined symbol: _Py_NoneStruct)
    binary, dirs, env = c_host(tmp_path, fmu_paths)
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
