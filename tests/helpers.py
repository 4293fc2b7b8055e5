"""Small helpers shared by the tests."""
import gc
import os
import signal
import struct
from multiprocessing.queues import SimpleQueue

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
