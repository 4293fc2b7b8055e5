"""The metrics of a run from the columns the compiled loop keeps of it, as :func:`orchestrator.cosim.metrics.compute`.

A run of a batch keeps no table: its loop holds, per run, the few columns the
metrics read (time, the link angles, the commands, H + H_c), and computes the
metrics when the run ends (:func:`compute`, compiled). The definitions are
those of :mod:`orchestrator.cosim.metrics`, term by term, and each sum adds its
terms as numpy's does (pairwise, :func:`pairwise_sum`), so that every metric
equals the table's to the last bit (tests/test_batch_metrics.py).
"""
import math

import numpy as np

from ..cosim import metrics as table_metrics

#: The metrics :func:`compute` gives, in the order of its result.
NAMES = ("final_error_l1", "overshoot_l1", "settling_time_l1", "iae_l1",
         "final_error_l2", "overshoot_l2", "settling_time_l2", "iae_l2",
         "max_abs_i_m1", "tv_i_m1", "chatter_i_m1", "max_abs_i_m2", "tv_i_m2", "chatter_i_m2",
         "h_zeta_max_increase", "activity_ratio", "converging")
#: The columns the loop keeps, in the order of its ``kept`` array.
KEPT = table_metrics.LINKS + table_metrics.COMMANDS + ("plant.H", "controller.H_c")


def kept_columns(columns):
    """The position in a row of each column of :data:`KEPT` (-1 where it is not recorded).

    Parameters
    ----------
    columns : sequence of str
        A schedule's recorded columns.

    Returns
    -------
    numpy.ndarray
        int64, one per column of :data:`KEPT`.
    """
    return np.array([columns.index(c) if c in columns else -1 for c in KEPT], dtype=np.int64)


def pairwise_sum(a, start, n):
    """The sum of ``a[start:start + n]`` as numpy adds a contiguous float64 array: pairwise, in blocks of 8.

    numpy halves a sum of more than 128 terms (the half rounded down to a multiple of 8) and adds
    the two sums; here that recursion runs on an explicit stack (the compiler takes no recursion).

    Parameters
    ----------
    a : numpy.ndarray
    start, n : int

    Returns
    -------
    float
    """
    if n <= 128:
        return _block_sum(a, start, n)
    depth = 64  # 2**64 terms would be needed to go deeper
    starts, counts = np.empty(depth, np.int64), np.empty(depth, np.int64)
    stages, lefts = np.zeros(depth, np.int64), np.empty(depth)
    starts[0], counts[0], top, value = start, n, 1, 0.0
    while top:
        k = top - 1
        m = counts[k]
        if m <= 128:
            value = _block_sum(a, starts[k], m)
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stages[k] == 0:  # the first half
            stages[k] = 1
            starts[top], counts[top], stages[top] = starts[k], half, 0
            top += 1
        elif stages[k] == 1:  # the second half
            lefts[k], stages[k] = value, 2
            starts[top], counts[top], stages[top] = starts[k] + half, m - half, 0
            top += 1
        else:
            value = lefts[k] + value
            stages[k] = 0
            top -= 1
    return value


def _block_sum(a, start, n):
    """numpy's sum of at most 128 terms: eight running sums, then the rest one by one."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[start + i]
        return total
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        k = start + i
        r0, r1, r2, r3 = r0 + a[k], r1 + a[k + 1], r2 + a[k + 2], r3 + a[k + 3]
        r4, r5, r6, r7 = r4 + a[k + 4], r5 + a[k + 5], r6 + a[k + 6], r7 + a[k + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += a[start + i]
        i += 1
    return total


def compute(t, kept, n, present, q_ref, diverged, states_finite, out, terms):
    """The metrics of one run into ``out`` (NaN where a metric is left out), from its kept columns.

    Parameters
    ----------
    t : numpy.ndarray
        The rows' times [s]; the first ``n`` are the run's.
    kept : numpy.ndarray
        ``(len(KEPT), rows)``: the kept columns, in the order of :data:`KEPT`.
    n : int
        The rows the run recorded (>= 1).
    present : numpy.ndarray
        Per column of :data:`KEPT`: recorded (True) or not.
    q_ref : tuple of float
        The set point q* [rad].
    diverged : bool
        The run stopped on a check.
    states_finite : bool
        Every recorded controller state was finite at every row.
    out : numpy.ndarray
        float64, one per :data:`NAMES`; ``converging`` is 1.0 or 0.0, NaN where unknown.
    terms : numpy.ndarray
        Scratch, at least ``n`` floats.
    """
    out[:] = math.nan
    for i in range(2):
        if present[i]:
            _link(t, kept[i], n, q_ref[i], out, 4 * i, terms)
    if present[4] and present[5]:
        low, rise = kept[4][0] + kept[5][0], 0.0
        for k in range(n):  # as numpy's running minimum and maximum: a NaN stays
            value = kept[4][k] + kept[5][k]
            low = _lower(low, value)
            rise = _higher(rise, value - low)
        out[14] = rise
    middle = 0.5 * (t[0] + t[n - 1])
    first_second = 0  # the first row at or after the middle, and the last row at or before it
    while t[first_second] < middle:
        first_second += 1
    last_first = n - 1
    while t[last_first] > middle:
        last_first -= 1
    second, first, any_command = 0.0, 0.0, False
    for i in range(2):
        if present[2 + i]:
            any_command = True
            _command(t, kept[2 + i], n, out, 8 + 3 * i, terms)  # leaves |u_k - u_{k-1}| in terms[k - 1]
            second += pairwise_sum(terms, first_second, n - 1 - first_second)
            first += pairwise_sum(terms, 0, last_first)
    if any_command:
        ratio = second / first if first > 0 else (0.0 if second == 0 else math.inf)
        out[15] = ratio
        dying_out = ratio < table_metrics.CONVERGING_RATIO or second < 1e-9
        out[16] = 1.0 if (not diverged and states_finite and dying_out) else 0.0


def _higher(a, b):
    """``max(a, b)`` as numpy's maximum takes it: NaN if either is."""
    return a if a != a or not b > a and b == b else b


def _lower(a, b):
    """``min(a, b)`` as numpy's minimum takes it: NaN if either is."""
    return a if a != a or not b < a and b == b else b


def _link(t, q, n, target, out, at, terms):
    """final_error, overshoot, settling_time and iae of one link (see :func:`orchestrator.cosim.metrics.compute`)."""
    step = abs(target - q[0]) or 1.0
    direction = math.copysign(1.0, target - q[0])
    band, worst, last_outside = 0.02 * step, -math.inf, -1
    for k in range(n):
        error = q[k] - target
        worst = _higher(worst, error * direction)
        if abs(error) > band:
            last_outside = k
        if k > 0:
            terms[k - 1] = (t[k] - t[k - 1]) * (abs(error) + abs(q[k - 1] - target)) / 2.0
    out[at] = q[n - 1] - target
    out[at + 1] = max(0.0, worst) / step * 100.0  # the builtin max, as the table's: NaN gives 0
    out[at + 2] = t[0] if last_outside < 0 else (math.nan if last_outside == n - 1 else t[last_outside + 1])
    out[at + 3] = pairwise_sum(terms, 0, n - 1) if n > 1 else 0.0


def _command(t, u, n, out, at, terms):
    """max_abs, tv and chatter of one command (see :func:`orchestrator.cosim.metrics.compute`)."""
    largest, since, window_start = abs(u[0]), t[n - 1] - table_metrics.CHATTER_WINDOW, -1
    for k in range(n):
        largest = _higher(largest, abs(u[k]))
        if window_start < 0 and t[k] >= since:
            window_start = k
        if k > 0:
            terms[k - 1] = abs(u[k] - u[k - 1])
    window = t[n - 1] - t[window_start]
    out[at] = largest
    out[at + 1] = pairwise_sum(terms, 0, n - 1)
    out[at + 2] = pairwise_sum(terms, window_start, n - 1 - window_start) / window if window > 0 else 0.0


def as_dict(values, present, diverged, diverged_at):
    """A run's metrics as :func:`orchestrator.cosim.metrics.compute` gives them, from :func:`compute`'s array.

    Parameters
    ----------
    values : numpy.ndarray
        One per :data:`NAMES`.
    present : sequence of bool
        Per column of :data:`KEPT`: recorded or not.
    diverged : bool
    diverged_at : float or None

    Returns
    -------
    dict
        The metrics the recorded columns allow, with ``diverged`` and ``diverged_at``.
    """
    out = {}
    groups = [(present[0], NAMES[0:4], values[0:4]), (present[1], NAMES[4:8], values[4:8])]
    groups += [(present[2], NAMES[8:11], values[8:11]), (present[3], NAMES[11:14], values[11:14])]
    groups += [(present[4] and present[5], NAMES[14:15], values[14:15])]
    for shown, names, numbers in groups:
        if shown:
            out.update((name, float(v)) for name, v in zip(names, numbers))
    if present[2] or present[3]:
        out["activity_ratio"], out["converging"] = float(values[15]), bool(values[16] == 1.0)
    else:
        out["activity_ratio"] = out["converging"] = None
    out["diverged"], out["diverged_at"] = bool(diverged), diverged_at
    return out
