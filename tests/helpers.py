"""Small helpers shared by the tests."""
import gc
import os
import signal
import struct
import subprocess
import sys
import time
import zipfile
from multiprocessing.queues import SimpleQueue
from pathlib import Path

import numpy as np


def gradient(f, x, eps=1e-6):
    """Central-difference gradient of a scalar function of a list."""
    out = []
    for j in range(len(x)):
        up, down = list(x), list(x)
        up[j] += eps
        down[j] -= eps
        out.append((f(up) - f(down)) / (2 * eps))
    return np.array(out)


def die_sending_a_result():
    """In a process pool's worker: start a result message of 1 MiB, write 1000 bytes of it, and die (SIGKILL)."""
    result_queue = next(o for o in gc.get_objects() if isinstance(o, SimpleQueue))  # the worker's only one
    os.write(result_queue._writer.fileno(), struct.pack("!i", 1 << 20) + bytes(1000))
    os.kill(os.getpid(), signal.SIGKILL)


ROOT = Path(__file__).resolve().parents[1]
C_HOST = ROOT / "examples" / "c_host" / "host.c"


def c_host(tmp_path, fmu_paths):
    """The C host of docs/other-tools.md, compiled, with the plant and SatPbc unpacked beside it, as a user runs them.

    Returns ``(binary, folders, env)``: ``env`` is this process's environment without anything that
    would help the FMUs find Python (nothing preloaded, no virtual environment).
    """
    binary = tmp_path / "host"
    subprocess.run(["gcc", "-O2", "-Wall", "-Werror", "-o", str(binary), str(C_HOST), "-ldl"], check=True)
    folders = []
    for model in ("FlexJointPlant", "SatPbc"):
        with zipfile.ZipFile(fmu_paths[model]) as z:
            z.extractall(tmp_path / model)
        folders.append(str(tmp_path / model))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "LD_", "FLEXCOSIM"))}
    return binary, folders, env


def start_cli(*args):
    """``flexcosim ARGS`` started in a session (process group) of its own, as a terminal starts a job."""
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=ROOT)


def wait_for(predicate, within):
    """True once ``predicate()`` is, polled for ``within`` seconds."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def group_gone(pgid, within):
    """True once no process of the group is left, polled for ``within`` seconds."""

    def gone():
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        return False

    return wait_for(gone, within)
