"""Small numerical helpers shared by the tests."""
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
