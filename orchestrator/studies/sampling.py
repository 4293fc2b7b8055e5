"""The samples of a ``[montecarlo]`` table: points of the unit cube, mapped through scipy.stats quantile functions.

Sample ``i`` is a function of the seed ``S``, the sampling method and ``i``
alone, never of the number of samples or of the workers:

- ``random``: sample ``i`` draws its point from its own generator,
  ``numpy.random.default_rng(SeedSequence(S, spawn_key=(i,)))``, which is
  ``SeedSequence(S).spawn(n)[i]`` for every ``n > i``.
- ``sobol``: one scrambled Sobol' sequence (``scipy.stats.qmc.Sobol``, its
  scrambling seeded by ``SeedSequence(S)``); sample ``i`` is its point ``i``,
  reached with ``fast_forward(i)``. The sequence is balanced at powers of 2:
  choose N = 2**m where that matters.
- ``lhs``: Latin hypercubes of ``block`` samples (``scipy.stats.qmc.LatinHypercube``);
  hypercube ``k`` is seeded by ``SeedSequence(S, spawn_key=(k,))``, and sample
  ``i`` is row ``i % block`` of hypercube ``i // block``. Every whole block is
  a Latin hypercube; choose N a multiple of ``block`` for full stratification.

Each coordinate ``u`` in (0, 1) becomes ``ppf(u)`` of its key's distribution
(:class:`orchestrator.cosim.schema.Distribution`): ``normal`` is
``scipy.stats.norm(mean, std)``, ``uniform`` ``scipy.stats.uniform(lower, upper - lower)``,
``lognormal`` ``scipy.stats.lognorm(s=sigma, scale=exp(mu))`` (mu and sigma
are those of the natural log of the value), ``truncnormal``
``scipy.stats.truncnorm`` of the normal (mean, std) cut to [lower, upper].
The same seed gives the same samples for the same scipy and numpy versions.
"""
import math
import warnings

import numpy as np


def frozen(distribution):
    """The scipy.stats frozen distribution of a :class:`~orchestrator.cosim.schema.Distribution`.

    Parameters
    ----------
    distribution : Distribution

    Returns
    -------
    scipy.stats.rv_continuous_frozen

    Raises
    ------
    ValueError
        An unknown kind.
    """
    from scipy import stats

    a, b = distribution.parameters
    if distribution.kind == "normal":
        return stats.norm(loc=a, scale=b)
    if distribution.kind == "uniform":
        return stats.uniform(loc=a, scale=b - a)
    if distribution.kind == "lognormal":
        return stats.lognorm(s=b, scale=math.exp(a))
    if distribution.kind == "truncnormal":
        return stats.truncnorm((distribution.lower - a) / b, (distribution.upper - a) / b, loc=a, scale=b)
    raise ValueError(f"unknown distribution {distribution.kind!r}")


def unit_points(sampling, dimensions, seed, start, stop, block=64):
    """Points ``start`` to ``stop - 1`` of a method's sequence in the unit cube.

    Parameters
    ----------
    sampling : str
        ``random``, ``sobol`` or ``lhs``.
    dimensions : int
        The number of sampled keys, >= 1.
    seed : int
        The study's seed, >= 0.
    start, stop : int
        The sample indices ``[start, stop)``.
    block : int
        ``lhs``: samples per Latin hypercube.

    Returns
    -------
    numpy.ndarray
        Shape ``(stop - start, dimensions)``; row ``j`` is the point of sample ``start + j``.

    Raises
    ------
    ValueError
        An unknown method.
    """
    from scipy.stats import qmc

    count = max(0, stop - start)
    if sampling == "random":
        rows = [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,))).random(dimensions)
                for i in range(start, stop)]
        return np.array(rows).reshape(count, dimensions)
    if sampling == "sobol":
        engine = qmc.Sobol(dimensions, scramble=True, rng=np.random.default_rng(np.random.SeedSequence(seed)))
        if start:  # fast_forward(0) overflows in scipy
            engine.fast_forward(start)
        with warnings.catch_warnings():  # the balance warning for n not a power of 2: said in the docs
            warnings.simplefilter("ignore", UserWarning)
            return engine.random(count) if count else np.empty((0, dimensions))
    if sampling == "lhs":
        rows, cubes = [], {}
        for i in range(start, stop):
            k = i // block
            if k not in cubes:
                rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
                cubes = {k: qmc.LatinHypercube(dimensions, rng=rng).random(block)}  # one hypercube held at a time
            rows.append(cubes[k][i % block])
        return np.array(rows).reshape(count, dimensions)
    raise ValueError(f"unknown sampling {sampling!r}")


def draw(table, seed, start, stop):
    """The sampled values of samples ``start`` to ``stop - 1``.

    Parameters
    ----------
    table : MonteCarlo
        The scenario's ``[montecarlo]`` table (:class:`orchestrator.cosim.schema.MonteCarlo`).
    seed : int
        The study's seed.
    start, stop : int
        The sample indices ``[start, stop)``.

    Returns
    -------
    list of dict
        Per sample, dotted key -> float, in the table's order.
    """
    points = unit_points(table.sampling, len(table.distributions), seed, start, stop, table.block)
    columns = [frozen(d).ppf(points[:, j]) for j, (_, d) in enumerate(table.distributions)]
    return [{key: float(column[row]) for (key, _), column in zip(table.distributions, columns)}
            for row in range(points.shape[0])]


def median(distribution):
    """The median of a distribution: the value each key is checked with before sampling.

    Parameters
    ----------
    distribution : Distribution

    Returns
    -------
    float
    """
    return float(frozen(distribution).ppf(0.5))
