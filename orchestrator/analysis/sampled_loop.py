"""The one-sample transition matrix of the linear sampled loop, as the master runs it.

The pieces: the plant's zero-order hold (:func:`zoh`), split where the command
changes inside the period (:func:`split_zoh`), the controller's own
discretisation (:func:`controller_map`), and the whole loop with its timing
(:func:`sampled_loop`): Gauss-Seidel or Jacobi, a command delay of whole
samples, a computation delay of a fraction of a sample, and a measurement
delay of whole samples. :mod:`orchestrator.analysis.sampled_data` re-exports
them and does the linearisation, the radius and the stability scan.
"""
import numbers

import numpy as np
from scipy.linalg import expm

from fmus.numerics import rk4_substeps


def zoh(A, B, h):
    """``(Phi, Gamma)``: exact discretisation of dx/dt = A x + B u with u held over h.

    x(t + h) = Phi x(t) + Gamma u(t), from the matrix exponential of
    ``[[A, B], [0, 0]] h``.

    Parameters
    ----------
    A : numpy.ndarray
        State matrix, shape ``(n, n)``.
    B : numpy.ndarray
        Input matrix, shape ``(n, m)``.
    h : float
        Hold interval [s].

    Returns
    -------
    Phi : numpy.ndarray
        exp(A h), shape ``(n, n)``.
    Gamma : numpy.ndarray
        (integral of exp(A s) ds over [0, h]) B, shape ``(n, m)``.
    """
    n, m = B.shape
    E = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    return E[:n, :n], E[:n, n:]


def split_zoh(A, B, h, d):
    """``(Phi, Gamma_1, Gamma_2)``: one period h whose held input changes at d h.

    With u = u_old over [0, d h) and u = u_new over [d h, h):
    x(h) = Phi x(0) + Gamma_1 u_old + Gamma_2 u_new. Two holds in a row,
    (Phi_a, Gamma_a) = zoh(d h) and (Phi_b, Gamma_b) = zoh((1 - d) h), give
    Phi = Phi_b Phi_a = exp(A h),
    Gamma_1 = Phi_b Gamma_a = (integral of exp(A (h - s)) ds over [0, d h]) B and
    Gamma_2 = Gamma_b = (integral of exp(A (h - s)) ds over [d h, h]) B;
    Gamma_1 + Gamma_2 is the Gamma of :func:`zoh` over h.

    Parameters
    ----------
    A : numpy.ndarray
        State matrix, shape ``(n, n)``.
    B : numpy.ndarray
        Input matrix, shape ``(n, m)``.
    h : float
        The period [s].
    d : float
        Where the input changes, as a fraction of h (0 <= d <= 1).

    Returns
    -------
    Phi : numpy.ndarray
        exp(A h), shape ``(n, n)``.
    Gamma_1 : numpy.ndarray
        Input matrix of u_old, shape ``(n, m)``; 0 at d = 0.
    Gamma_2 : numpy.ndarray
        Input matrix of u_new, shape ``(n, m)``; 0 at d = 1.
    """
    Phi_a, Gam_a = zoh(A, B, d * h)
    Phi_b, Gam_b = zoh(A, B, (1.0 - d) * h)
    return Phi_b @ Phi_a, Phi_b @ Gam_a, Gam_b


def controller_map(A_c, B_c, h, method, max_step):
    """``(A_d, B_d)`` of one controller step of length h, as the FMU computes it.

    x_c(t + h) = A_d x_c(t) + B_d y with y held over the step: one explicit
    Euler update, or n = :func:`fmus.numerics.rk4_substeps` RK4 sub-steps of length h/n.

    Parameters
    ----------
    A_c : numpy.ndarray
        Controller state matrix, shape ``(n_c, n_c)``.
    B_c : numpy.ndarray
        Controller input matrix, shape ``(n_c, n_y)``.
    h : float
        Controller step [s].
    method : {"rk4", "euler"}
        The FMU's ``observer_method``; any value but ``"euler"`` is taken as
        ``"rk4"``.
    max_step : float
        Longest RK4 sub-step [s]; unused by ``"euler"``.

    Returns
    -------
    A_d : numpy.ndarray
        Shape ``(n_c, n_c)``: I + h A_c (euler) or R^n (rk4).
    B_d : numpy.ndarray
        Shape ``(n_c, n_y)``: h B_c (euler) or (I + R + ... + R^{n-1}) S (rk4).
    """
    n = A_c.shape[0]
    I = np.eye(n)
    if method == "euler":
        return I + h * A_c, h * B_c
    steps = rk4_substeps(h, max_step)
    Z = A_c * (h / steps)
    R = I + Z @ (I + Z @ (I + Z @ (I + Z / 4) / 3) / 2)  # RK4 on a linear system: Taylor to 4th order
    S = (h / steps) * (I + Z @ (I + Z @ (I + Z / 4) / 3) / 2) @ B_c
    A_d, B_d = I, np.zeros_like(B_c)
    for _ in range(steps):
        A_d, B_d = R @ A_d, R @ B_d + S
    return A_d, B_d


def _check_timing(delay, computation_delay, measurement_delay):
    for name, value in (("delay", delay), ("measurement_delay", measurement_delay)):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{name} = {value!r} must be a whole number of samples >= 0")
    if not (isinstance(computation_delay, numbers.Real) and 0.0 <= computation_delay < 1.0):
        raise ValueError(f"computation_delay = {computation_delay!r} must be a fraction of the step in [0, 1) "
                         "(a whole sample more is delay + 1)")


def sampled_loop(plant, controller, h, method, max_step, algorithm="gauss-seidel", delay=0, *,
                 computation_delay=0.0, measurement_delay=0):
    """The matrix M of one controller sample of the whole loop, x_{k+1} = M x_k.

    The loop's timing, with t_k = k h and y_k = C_p x_p(t_k):

    ==============  ==========================================================  ======
    symbol          meaning                                                     unit
    ==============  ==========================================================  ======
    h               controller step, the sampling period                        s
    D_y             ``measurement_delay``: the controller's input at t_k is     --
                    y_{k-D_y} (the y's still on their way are states)
    j               1 for Jacobi (the feedthrough uses the input set at         --
                    t_{k-1}: u_k is read before y is set), 0 for Gauss-Seidel
    u_k             C_c x_c(t_k) + D_c y_{k-D_y-j}, the command computed at t_k  A
    D               ``delay``: whole samples of command delay                   --
    d               ``computation_delay``: u_k takes effect at t_{k+D} + d h    --
    Phi, Gamma      :func:`zoh` of (A_p, B_p) over h                            --
    Gamma_1, _2     :func:`split_zoh` of (A_p, B_p) over h at d h               --
    A_d, B_d        :func:`controller_map` of (A_c, B_c)                        --
    ==============  ==========================================================  ======

    Over [t_k, t_k + d h) the plant gets the command applied last,
    u_{k-D-1}, and over [t_k + d h, t_{k+1}) the new one, u_{k-D}, so

        x_p(t_{k+1}) = Phi x_p + Gamma_1 u_{k-D-1} + Gamma_2 u_{k-D}
        x_c(t_{k+1}) = A_d x_c + B_d y_{k-D_y}

    and at d = 0 the first term vanishes: x_p(t_{k+1}) = Phi x_p + Gamma u_{k-D}.
    The past values the right-hand sides need become states: the state is
    (x_p, x_c, y_1 .. y_m, u_1 .. u_n) with y_i = y_{k-i}, m = D_y + j, and
    u_i = u_{k-i}, n = D + (1 if d > 0 else 0); each sample shifts them,
    y_1 <- y_k and u_1 <- u_k. So d = 0 builds exactly the matrix of a
    command delay of D samples, and d -> 1 tends to the one of D + 1 samples
    (Gamma_1 -> Gamma, Gamma_2 -> 0) on the same state. Jacobi without a
    measurement delay has y_1 = y_{k-1} as its held input; with one, the
    connection delays the values it carries and Jacobi's own lag comes on
    top: the state update sees y_{k-D_y}, the feedthrough y_{k-D_y-1}.

    Parameters
    ----------
    plant : tuple of numpy.ndarray
        ``(A_p, B_p, C_p)`` as :func:`orchestrator.analysis.sampled_data.linear_models` returns it.
    controller : tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)``, usually reduced by :func:`orchestrator.analysis.sampled_data.reduce`.
    h : float
        Controller step, the sampling period [s].
    method : {"rk4", "euler"}
        The controller FMU's ``observer_method`` (see :func:`controller_map`).
    max_step : float
        Longest RK4 sub-step of the controller [s].
    algorithm : {"gauss-seidel", "jacobi"}
        The master's algorithm; any value but ``"jacobi"`` is taken as
        ``"gauss-seidel"``. Jacobi adds n_y states (j = 1 above).
    delay : int
        D, whole samples between computing and applying a command (the
        scenario's ``delay_steps``, on the command path).
    computation_delay : float
        d, the fraction of a step, in [0, 1), after t_{k+D} at which u_k
        takes effect; d > 0 adds 2 states (the command applied last).
    measurement_delay : int
        D_y, whole samples of delay on the measurement path, plant to
        controller; adds D_y n_y states.

    Returns
    -------
    numpy.ndarray
        The transition matrix M, square of size 8 + n_c + (D_y + j) n_y +
        (D + (1 if d > 0 else 0)) 2.

    Raises
    ------
    ValueError
        ``delay`` or ``measurement_delay`` is not a whole number >= 0, or
        ``computation_delay`` is not in [0, 1).
    """
    _check_timing(delay, computation_delay, measurement_delay)
    (A_p, B_p, C_p), (A_c, B_c, C_c, D_c) = plant, controller
    d = float(computation_delay)
    if d:
        Phi, Gam_old, Gam = split_zoh(A_p, B_p, h, d)
    else:
        Phi, Gam = zoh(A_p, B_p, h)
    A_d, B_d = controller_map(A_c, B_c, h, method, max_step)
    n_p, n_c, n_y, n_u = A_p.shape[0], A_c.shape[0], C_p.shape[0], B_p.shape[1]
    j = 1 if algorithm == "jacobi" else 0
    n_ys, n_us = measurement_delay + j, delay + (1 if d else 0)
    start_u = n_p + n_c + n_ys * n_y
    n = start_u + n_us * n_u
    P, X = slice(0, n_p), slice(n_p, n_p + n_c)
    Y = [slice(n_p + n_c + i * n_y, n_p + n_c + (i + 1) * n_y) for i in range(n_ys)]
    U = [slice(start_u + i * n_u, start_u + (i + 1) * n_u) for i in range(n_us)]

    def past_y(rows, i, gain):  # rows get gain y_{k-i}: from x_p for i = 0, else from the held y_i
        if i:
            rows[:, Y[i - 1]] = gain
        else:
            rows[:, P] = gain @ C_p

    u_k = np.zeros((n_u, n))  # the command computed now, as a row block over the state
    u_k[:, X] = C_c
    past_y(u_k, measurement_delay + j, D_c)
    applied = np.eye(n_u, n, U[delay - 1].start) if delay else u_k  # u_{k-D}
    M = np.zeros((n, n))
    M[P] = Gam @ applied
    if d:
        M[P, U[delay]] += Gam_old  # u_{k-D-1}, over [t_k, t_k + d h)
    M[P, P] += Phi
    M[X, X] = A_d
    past_y(M[X], measurement_delay, B_d)
    for i, block in enumerate(Y):
        if i:
            M[block, Y[i - 1]] = np.eye(n_y)
        else:
            M[block, P] = C_p
    for i, block in enumerate(U):
        M[block] = u_k if i == 0 else np.eye(n_u, n, U[i - 1].start)
    return M
