"""Linear sampled-data analysis of a scenario's loop at the set point.

1. Linearise at the equilibrium, from the FMU equations: the plant
   dx/dt = A_p x + B_p u, y = C_p x, and the controller
   dx_c/dt = A_c x_c + B_c y, u = C_c x_c + D_c y (central differences).
2. Plant with zero-order hold over h: expm([[A_p, B_p], [0, 0]] h) gives
   Phi_p and Gamma_p. (The plant FMU integrates to 1e-10, so it is exact here.)
3. Controller as its FMU discretises itself: ``euler`` gives
   A_d = I + h A_c, B_d = h B_c; ``rk4`` gives the exact map of n RK4 sub-steps
   of length h/n <= max_step, A_d = R^n, B_d = (I + R + ... + R^{n-1}) S.
4. One sample of the loop, as the master runs it (see :mod:`orchestrator.cosim.master`):
   u_k = C_c x_c + D_c y_c with y_c = y_k (gauss-seidel) or y_{k-1} (jacobi,
   an extra state), applied after D samples, a fraction d of a step late,
   with the measurements D_y samples old (extra states). D, D_y and d come
   from the scenario's system (:func:`orchestrator.analysis.loop.from_scenario`:
   the connections' delays, the sensors on the measurement path, taken as
   unity gain, and ``[controller.timing]``); what that leaves out (a
   sensor's quantisation, the controller's jitter) is listed in the result.
   Steps 2 to 4 live in :mod:`orchestrator.analysis.sampled_loop`, and are
   importable from here.
5. Stable when the spectral radius is below 1. It is scanned on a log grid of
   h (it need not be monotonic in h) and the first crossing is bisected.

Controller states that nothing drives and that drive nothing (x_cl when
alpha_l = 0) have an eigenvalue at exactly 0 (1 after sampling) for every h;
they are reported as ``decoupled_states`` and left out of the verdicts.
"""
import numpy as np
from threadpoolctl import threadpool_limits

from fmus.controller.interface import ObserverOptions
from fmus.plant import flexjoint

from .. import registry
from ..errors import ScenarioError
from . import linearization, loop
from .reference import measurements
from .sampled_loop import controller_map, sampled_loop, split_zoh, zoh  # noqa: F401  (importable from here)

SCAN = (1e-4, 2.0, 400)  # smallest, largest controller step [s], grid points


def loop_parameters(resolved):
    """The loop's equations and parameters, from a resolved scenario with flexcosim's own models.

    Parameters
    ----------
    resolved : Resolved
        See :func:`orchestrator.cosim.resolve.resolve`.

    Returns
    -------
    tuple
        ``(law, law_P, plant_P, observer)``: the law module, its parameters,
        the plant's parameters and the :class:`ObserverOptions` (its
        defaults for a stateless law, which has no observer).

    Raises
    ------
    ScenarioError
        The scenario has no component ``plant`` or ``controller``, or one of them is not one
        of flexcosim's models.
    """
    scenario = resolved.scenario
    if resolved.plant is None or resolved.controller is None or resolved.plant.model is None or resolved.law is None:
        given = ", ".join(f"{name} = {scenario.component(name).fmu!r}" for name in ("plant", "controller")
                          if name in scenario.names) or "neither"
        raise ScenarioError([f"{scenario.source}: the analysis needs the components plant and controller of "
                             f"flexcosim's own models (one of {', '.join(registry.names('plant'))} and one of "
                             f"{', '.join(registry.names('controller'))}), got {given}"])
    return resolved.law, resolved.law_parameters, resolved.plant_parameters, resolved.observer or ObserverOptions()


def linear_models(law, law_P, plant_P):
    """Plant ``(A_p, B_p, C_p)`` and controller ``(A_c, B_c, C_c, D_c)`` at the equilibrium.

    Both are central-difference Jacobians of the FMU equations at
    :func:`orchestrator.analysis.linearization.equilibrium` with u = 0: the
    plant dx/dt = A_p x + B_p u, y = C_p x from plant state x (q_l, q_m,
    p_l, p_m) and current command u = i_m [A], y the measurements named by
    ``law.INPUTS``. The amplifier is taken in its linear range, tau = k_tau u
    (its clipping is inactive at u = 0, and a dead zone is left out), and the
    motors without friction (eq. ``sys`` as published): at rest, in a dead
    zone or stuck, they are not smooth (:func:`orchestrator.analysis.loop.from_scenario`
    lists them in ``left_out``). The controller
    dx_c/dt = A_c x_c + B_c y, u = C_c x_c + D_c y.

    Parameters
    ----------
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P : dataclass
        Its parameters (``law.Parameters``), set point q_* included.
    plant_P : PlantParameters
        The plant's parameters.

    Returns
    -------
    plant : tuple of numpy.ndarray
        ``(A_p, B_p, C_p)``, of shapes ``(8, 8)``, ``(8, 2)`` and
        ``(n_y, 8)``, with n_y = ``len(law.INPUTS)`` (8 for the PI-PBC,
        4 for the position-only laws).
    controller : tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)``, of shapes ``(n_c, n_c)``, ``(n_c, n_y)``,
        ``(2, n_c)`` and ``(2, n_y)``, with n_c = ``len(law.STATES)`` (0 for
        the stateless PI-PBC: A_c, B_c and C_c are then empty).
    """
    z = linearization.equilibrium(law, law_P)
    x_eq, xc_eq = z[:8], z[8:]

    def plant_f(v):
        x, u = list(v[:8]), v[8:]
        return list(flexjoint.derivatives(plant_P, x, [plant_P.k_tau1 * u[0], plant_P.k_tau2 * u[1]])) + [0.0, 0.0]

    J = linearization.jacobian(plant_f, np.concatenate([x_eq, [0.0, 0.0]]))
    A_p, B_p = J[:8, :8], J[:8, 8:]
    C_p = linearization.jacobian(lambda x: measurements(plant_P, list(x), law) + [0.0] * (8 - len(law.INPUTS)),
                                 x_eq)[: len(law.INPUTS)]
    y_eq = measurements(plant_P, list(x_eq), law)
    n_c, n_y = len(law.STATES), len(law.INPUTS)

    def ctrl_f(v):
        x_c, y = list(v[:n_c]), list(v[n_c:])
        return list(law.state_derivative(law_P, x_c, y)) + list(law.control(law_P, x_c, y))

    Jc = linearization.jacobian(lambda v: ctrl_f(v) + [0.0] * (n_c + n_y - n_c - 2),
                                np.concatenate([xc_eq, y_eq]))[: n_c + 2]
    return (A_p, B_p, C_p), (Jc[:n_c, :n_c], Jc[:n_c, n_c:], Jc[n_c:, :n_c], Jc[n_c:, n_c:])


def decoupled(controller):
    """Indices of controller states with zero rows in A_c and B_c and zero columns in A_c and C_c.

    Such a state is neither driven by y nor by another state, and drives
    neither u nor another state (x_cl when alpha_l = 0): its eigenvalue is 0
    in continuous time and 1 after sampling, whatever the step.

    Parameters
    ----------
    controller : tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)`` as :func:`linear_models` returns it.

    Returns
    -------
    list of int
        Indices into the controller state x_c (and ``law.STATES``), ascending;
        empty when every state is coupled.
    """
    A_c, B_c, C_c, _ = controller
    A_off = A_c - np.diag(np.diag(A_c))
    return [i for i in range(A_c.shape[0])
            if not (A_c[i].any() or B_c[i].any() or A_off[:, i].any() or C_c[:, i].any())]


def reduce(controller, drop):
    """The controller without the states ``drop``.

    Parameters
    ----------
    controller : tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)`` as :func:`linear_models` returns it.
    drop : collection of int
        Indices of the controller states to remove (see :func:`decoupled`).

    Returns
    -------
    tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)`` with the rows and columns of ``drop``
        removed from A_c, the rows from B_c and the columns from C_c; D_c is
        unchanged.
    """
    A_c, B_c, C_c, D_c = controller
    keep = [i for i in range(A_c.shape[0]) if i not in drop]
    return A_c[np.ix_(keep, keep)], B_c[keep], C_c[:, keep], D_c


def continuous_loop(plant, controller):
    """The continuous-time closed-loop matrix of plant and controller.

    With u = C_c x_c + D_c C_p x_p fed back without sampling.

    Parameters
    ----------
    plant : tuple of numpy.ndarray
        ``(A_p, B_p, C_p)`` as :func:`linear_models` returns it.
    controller : tuple of numpy.ndarray
        ``(A_c, B_c, C_c, D_c)``, possibly reduced by :func:`reduce`.

    Returns
    -------
    numpy.ndarray
        ``[[A_p + B_p D_c C_p, B_p C_c], [B_c C_p, A_c]]`` on the state
        (x_p, x_c), of shape ``(8 + n_c, 8 + n_c)``.
    """
    (A_p, B_p, C_p), (A_c, B_c, C_c, D_c) = plant, controller
    return np.block([[A_p + B_p @ D_c @ C_p, B_p @ C_c], [B_c @ C_p, A_c]])


def spectral_radius(matrix):
    """The largest eigenvalue modulus of a square matrix; 0.0 for an empty one.

    Parameters
    ----------
    matrix : numpy.ndarray
        Square, e.g. :func:`sampled_loop`'s.

    Returns
    -------
    float
        max |lambda_i|; below 1 means the sampled loop is stable.
    """
    return float(np.max(np.abs(np.linalg.eigvals(matrix)))) if matrix.size else 0.0


def max_stable_step(radius_of, scan=SCAN, rtol=1e-6):
    """Largest h below which ``radius_of(h) < 1``: log-grid scan, then bisection of the first crossing.

    The radius need not be monotonic in h: only the first crossing of the
    grid is bisected, so a loop may be stable again at larger steps.

    Parameters
    ----------
    radius_of : callable
        ``radius_of(h) -> float``: the spectral radius of the sampled loop at
        step h [s].
    scan : tuple
        ``(smallest, largest, points)``: the geometric grid of steps [s]
        (default :data:`SCAN`).
    rtol : float
        Bisection stops when the bracket is narrower than ``rtol`` times its
        lower end.

    Returns
    -------
    float or None
        The stable (lower) end of the bisected bracket [s]; None when the loop
        is stable over the whole scanned range, and 0.0 when it is unstable
        already at the smallest step.
    """
    grid = np.geomspace(*scan)
    stable = [radius_of(h) < 1.0 for h in grid]
    if all(stable):
        return None
    first = stable.index(False)
    if first == 0:
        return 0.0
    lo, hi = grid[first - 1], grid[first]
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius_of(mid) < 1.0 else (lo, mid)
    return float(lo)


def analyze(resolved, scan=True):
    """The JSON-ready analysis of a scenario: conditions, eigenvalues, sampled-data stability.

    Parameters
    ----------
    resolved : Resolved
        The scenario with its parameters resolved (:func:`orchestrator.cosim.resolve.resolve`).
    scan : bool
        Search for ``max_stable_step``; with False it is None.

    Returns
    -------
    dict
        ``model``, ``conditions`` (margin and verdict per gain condition),
        ``eigenvalues`` of the continuous loop, ``hurwitz``,
        ``decoupled_states``, the sampling settings (``controller_step`` [s],
        ``observer_method``, ``max_step`` [s], ``algorithm``, the master's
        ``delay_steps``, and the loop's ``command_delay`` and
        ``measurement_delay`` [controller samples] and ``computation_delay``
        [fraction of a step]), ``sensors`` (on the measurement path, taken as
        unity gain), ``left_out`` (what the linearisation leaves out, per
        component), ``spectral_radius`` at the scenario's step and
        ``max_stable_step`` [s] (None: stable on the whole scan; 0.0: unstable
        at its smallest step). The scan holds the delays in controller samples.

    Raises
    ------
    ScenarioError
        The scenario's system is not a loop of flexcosim's own plant, sensors and controller that
        the sampled loop represents exactly (:func:`orchestrator.analysis.loop.from_scenario`), or
        its values are so extreme that the linearisation overflows or its matrices are singular.
    """
    # The matrices are at most about 20 x 20: BLAS threads only add synchronisation, and they
    # oversubscribe the cores while sweep workers run (measured: 1.34 s against 0.64 s under load).
    # overflow and invalid values raise, so that extreme parameters end in the message below, not a NaN
    with threadpool_limits(limits=1, user_api="blas"), np.errstate(over="raise", invalid="raise", divide="raise"):
        try:
            return _analyze(resolved, scan)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as error:  # extreme but finite values
            raise ScenarioError([f"{resolved.scenario.source}: the linear analysis cannot handle these parameters "
                                 f"({type(error).__name__}: {error})"]) from None


def _analyze(resolved, scan):
    scenario = resolved.scenario
    law, law_P, plant_P, observer = loop_parameters(resolved)
    timing = loop.from_scenario(resolved)
    method, max_step = observer.observer_method, observer.max_step
    plant, controller = linear_models(law, law_P, plant_P)
    drop = decoupled(controller)
    reduced = reduce(controller, drop)
    eig = np.linalg.eigvals(continuous_loop(plant, controller))
    algorithm, h = scenario.algorithm, scenario.controller.step

    def radius_of(step):
        return spectral_radius(sampled_loop(plant, reduced, step, method, max_step, algorithm, timing.command_delay,
                                            computation_delay=timing.computation_delay,
                                            measurement_delay=timing.measurement_delay))

    conditions = {name: dict(margin=float(m), holds=bool(m > 0))
                  for name, m in law.gain_conditions(law_P, plant_P).items()}
    order = np.lexsort((eig.imag, eig.real))
    return dict(
        model=resolved.controller.model.name, conditions=conditions,
        eigenvalues=[[float(e.real), float(e.imag)] for e in eig[order]],
        hurwitz=linearization.is_hurwitz(continuous_loop(plant, reduced)),
        decoupled_states=[law.STATES[i] for i in drop],
        controller_step=h, observer_method=method, max_step=max_step, algorithm=algorithm,
        delay_steps=scenario.delay_steps, command_delay=timing.command_delay,
        measurement_delay=timing.measurement_delay, computation_delay=timing.computation_delay,
        sensors=list(timing.sensors), left_out=list(timing.left_out),
        spectral_radius=radius_of(h), max_stable_step=max_stable_step(radius_of) if scan else None,
        scanned_steps=[SCAN[0], SCAN[1]],
    )
