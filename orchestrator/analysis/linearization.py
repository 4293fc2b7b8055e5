"""The closed loop linearised at the set point: numerically and as in the paper.

Two independent routes to the same matrix, so each checks the other:

- :func:`closed_loop_jacobian`: central differences of the nonlinear
  closed-loop right-hand side (the FMU equations) at the equilibrium;
- :func:`paper_matrix`: F_zeta (Hess H_zeta)_* of eqs. ``Fzeta`` and
  ``hesszeta`` for Prop. 2, and the matrix script A of eq. ``A`` for Prop. 3.

Coordinates are the paper's: zeta = (q_l, q_m, p_l, p_m, x_cl, x_cm) and,
for Prop. 3, xi = (zeta, sigma).
"""
import numpy as np

from fmus.plant import flexjoint

from .reference import closed_loop_rhs


def equilibrium(law, law_P):
    """The closed-loop equilibrium: q_l = q_m = q_*, p = 0, and the law's equilibrium states.

    Parameters
    ----------
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P : dataclass
        Its parameters.

    Returns
    -------
    numpy.ndarray
        (q_l, q_m, p_l, p_m, x_c) at the equilibrium.
    """
    q_ref = [law_P.q_ref1, law_P.q_ref2]
    return np.array(q_ref + q_ref + [0.0] * 4 + list(law.equilibrium_states(law_P)))


def jacobian(f, z, eps=1e-6):
    """Central-difference Jacobian of ``f(z)`` (list-valued) at ``z``.

    Component j is perturbed by ``eps * max(1, |z_j|)`` either side.

    Parameters
    ----------
    f : callable
        ``f(z)`` for an array ``z`` of shape ``(n,)``, returning a sequence of
        exactly n floats (callers pad a shorter output with zeros).
    z : array_like
        The point, n values.
    eps : float
        Relative perturbation (absolute for |z_j| < 1).

    Returns
    -------
    numpy.ndarray
        ``J[i, j] = d f_i / d z_j``, shape ``(n, n)``.
    """
    z = np.asarray(z, dtype=float)
    J = np.empty((len(z), len(z)))
    for j in range(len(z)):
        dz = np.zeros_like(z)
        dz[j] = eps * max(1.0, abs(z[j]))
        J[:, j] = (np.asarray(f(z + dz)) - np.asarray(f(z - dz))) / (2.0 * dz[j])
    return J


def closed_loop_jacobian(plant_P, law, law_P):
    """Jacobian of the continuous-time closed loop at its equilibrium.

    Central differences (:func:`jacobian`) of
    :func:`orchestrator.analysis.reference.closed_loop_rhs` at
    :func:`equilibrium`.

    Parameters
    ----------
    plant_P : PlantParameters
        The plant's parameters.
    law : module
        A controller law of :mod:`fmus.controller`.
    law_P : dataclass
        Its parameters (``law.Parameters``).

    Returns
    -------
    numpy.ndarray
        Shape ``(8 + n_c, 8 + n_c)`` on (q_l, q_m, p_l, p_m, x_c), n_c =
        ``len(law.STATES)``: ``(8, 8)`` for the PI-PBC, ``(12, 12)`` on zeta
        for Prop. 2, ``(14, 14)`` on xi for Prop. 3.
    """
    f = closed_loop_rhs(plant_P, law, law_P)
    return jacobian(lambda z: f(0.0, z), equilibrium(law, law_P))


def _diag(P, *stems):
    return np.diag([getattr(P, f"{s}{i}") for s in stems for i in (1, 2)])


def _inverse_mass(plant_P, q_l2):
    m11, m12, m22 = flexjoint.link_inertia(plant_P, q_l2)
    M = np.zeros((4, 4))
    M[:2, :2] = [[m11, m12], [m12, m22]]
    M[2, 2], M[3, 3] = plant_P.I_m1, plant_P.I_m2
    return np.linalg.inv(M)


def paper_matrix(plant_P, law_P):
    """F_zeta (Hess H_zeta)_* (Prop. 2), or script A when ``law_P`` has sigma gains (Prop. 3).

    Built from the paper's formulas, not by differentiation: the Hessian is
    taken at the set point (M_l at q_l2 = q_*2, saturation slopes
    alpha beta). It uses the paper's units, k_tau = 1 N m/A; ``plant_P``'s
    torque constants are not read, so it agrees with :func:`closed_loop_jacobian`
    only when they are 1.

    Parameters
    ----------
    plant_P : PlantParameters
        The plant's parameters (inertias, dampings D_l, D_m, stiffnesses k_s).
    law_P : sat_pbc.Parameters or sat_int_pbc.Parameters
        Gains and set point of Prop. 2, or of Prop. 3 (it has ``alpha_s1``).

    Returns
    -------
    numpy.ndarray
        ``(12, 12)`` on zeta = (q_l, q_m, p_l, p_m, x_cl, x_cm) for Prop. 2;
        ``(14, 14)`` on xi = (zeta, sigma) for Prop. 3.
    """
    I2, I4, Z2, Z4 = np.eye(2), np.eye(4), np.zeros((2, 2)), np.zeros((4, 4))
    R2 = _diag(plant_P, "D_l", "D_m")
    Gamma = np.vstack([I2, -I2])
    F = np.block([
        [Z4, I4, np.zeros((4, 2)), np.zeros((4, 2))],
        [-I4, -R2, Gamma, np.zeros((4, 2))],
        [np.zeros((2, 8)), -_diag(law_P, "R_cl")[:2, :2], Z2],
        [np.zeros((2, 8)), Z2, -_diag(law_P, "R_cm")[:2, :2]],
    ])
    A = np.diag([law_P.beta_l1 * law_P.alpha_l1, law_P.beta_l2 * law_P.alpha_l2,
                 law_P.beta_m1 * law_P.alpha_m1, law_P.beta_m2 * law_P.alpha_m2])
    K_s = _diag(plant_P, "k_s")[:2, :2]
    K_S = np.block([[K_s, -K_s], [-K_s, K_s]])
    K_C = np.block([[Z2, Z2], [Z2, _diag(law_P, "K_c")[:2, :2]]])
    hess = np.block([
        [K_S + A, Z4, A],
        [Z4, _inverse_mass(plant_P, law_P.q_ref2), Z4],
        [A, Z4, A + K_C],
    ])
    F_hess = F @ hess
    if not hasattr(law_P, "alpha_s1"):
        return F_hess
    A_sigma = np.diag([law_P.beta_s1 * law_P.alpha_s1, law_P.beta_s2 * law_P.alpha_s2])
    A_xi1 = np.vstack([np.zeros((6, 2)), -A_sigma, np.zeros((4, 2))])
    A_xi2 = np.vstack([np.zeros((2, 2)), A_sigma, np.zeros((8, 2))])
    K_sigma = np.diag([law_P.K_sigma1, law_P.K_sigma2])
    return np.block([[F_hess, A_xi1], [A_xi2.T, -K_sigma]])


def is_hurwitz(matrix):
    """True when every eigenvalue has a negative real part.

    Parameters
    ----------
    matrix : numpy.ndarray
        Square, e.g. :func:`paper_matrix`'s.

    Returns
    -------
    bool
        Strictly negative real parts only: an eigenvalue at 0 gives False.
    """
    return bool(np.all(np.linalg.eigvals(matrix).real < 0.0))
