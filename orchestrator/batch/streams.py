"""The Encoder's noise stream, reproduced for the compiled loop: ``random.Random(seed).gauss(0.0, 1.0)``, draw by draw.

The Encoder FMU draws its noise from the standard library's generator
(:func:`fmus.sensor.encoder.noise_generator`). A batch runs the same stream per
run: CPython's Mersenne Twister (MT19937, seeded by ``init_by_array`` from the
seed's 32-bit words, as ``random.seed`` does for an int), its 53-bit floats
(``genrand_res53``), and its Gaussian (a Box-Muller pair, the second value
kept for the next draw), all as CPython's ``_randommodule.c`` and ``random.py``
compute them. A test checks it against ``random.Random`` for many seeds.

A generator is an array of 627 uint64: the 624 words of the state, the index
of the next word, whether a Gaussian is kept, and that Gaussian's bits.
"""
import math

import numpy as np

N, M = 624, 397
_U = np.uint64
_MATRIX_A, _UPPER, _LOWER, _MASK32 = _U(0x9908B0DF), _U(0x80000000), _U(0x7FFFFFFF), _U(0xFFFFFFFF)
#: The length of a generator's words: the 624 of the state, the index of the next, whether a Gaussian is kept.
SIZE = N + 2
_INDEX, _KEPT = N, N + 1
_TWOPI = 2.0 * math.pi


def seed_words(seed):
    """The 32-bit words ``random.seed(seed)`` gives MT19937's ``init_by_array``, low word first.

    Parameters
    ----------
    seed : int

    Returns
    -------
    numpy.ndarray
        uint64 words (at least one).
    """
    n, words = abs(int(seed)), []
    while n:
        words.append(n & 0xFFFFFFFF)
        n >>= 32
    return np.array(words or [0], dtype=np.uint64)


def seeded(words, mt):
    """Seed ``mt`` (:data:`SIZE` uint64) as ``random.Random`` seeds MT19937 from ``words`` (init_by_array).

    Parameters
    ----------
    words : numpy.ndarray
        From :func:`seed_words`.
    mt : numpy.ndarray
        uint64, :data:`SIZE`; overwritten.

    Returns
    -------
    numpy.ndarray
        ``mt``.
    """
    mt[0] = _U(19650218)
    for i in range(1, N):
        mt[i] = (_U(1812433253) * (mt[i - 1] ^ (mt[i - 1] >> _U(30))) + _U(i)) & _MASK32
    i, j, length = 1, 0, len(words)
    for _ in range(max(N, length)):
        mixed = ((mt[i - 1] ^ (mt[i - 1] >> _U(30))) * _U(1664525)) & _MASK32
        mt[i] = ((mt[i] ^ mixed) + words[j] + _U(j)) & _MASK32
        i, j = i + 1, j + 1
        if i >= N:
            mt[0], i = mt[N - 1], 1
        if j >= length:
            j = 0
    for _ in range(N - 1):
        mixed = ((mt[i - 1] ^ (mt[i - 1] >> _U(30))) * _U(1566083941)) & _MASK32
        mt[i] = ((mt[i] ^ mixed) - _U(i)) & _MASK32  # unsigned: wraps as C's does
        i += 1
        if i >= N:
            mt[0], i = mt[N - 1], 1
    mt[0] = _U(0x80000000)
    mt[_INDEX], mt[_KEPT] = _U(N), _U(0)
    return mt


def _word(mt):
    """MT19937's next 32-bit output (genrand_uint32)."""
    if mt[_INDEX] >= _U(N):
        for k in range(N):
            y = (mt[k] & _UPPER) | (mt[(k + 1) % N] & _LOWER)
            mt[k] = mt[(k + M) % N] ^ (y >> _U(1)) ^ (_MATRIX_A if y & _U(1) else _U(0))
        mt[_INDEX] = _U(0)
    index = int(mt[_INDEX])
    y = mt[index]
    mt[_INDEX] = _U(index + 1)
    y ^= y >> _U(11)
    y ^= (y << _U(7)) & _U(0x9D2C5680)
    y ^= (y << _U(15)) & _U(0xEFC60000)
    y ^= y >> _U(18)
    return y & _MASK32


def uniform(mt):
    """``random.random()``: a float in [0, 1) from two words (genrand_res53).

    Parameters
    ----------
    mt : numpy.ndarray

    Returns
    -------
    float
    """
    a, b = _word(mt) >> _U(5), _word(mt) >> _U(6)
    return (float(a) * 67108864.0 + float(b)) * (1.0 / 9007199254740992.0)


def gauss(mt, kept):
    """``random.gauss(0.0, 1.0)``: the value kept from the last pair, or the first of a new Box-Muller pair.

    Parameters
    ----------
    mt : numpy.ndarray
        The generator's words.
    kept : numpy.ndarray
        float64, one: the second value of the last pair, while ``mt`` says one is kept.

    Returns
    -------
    float
    """
    if mt[_KEPT]:
        mt[_KEPT] = _U(0)
        return 0.0 + kept[0] * 1.0
    x2pi = uniform(mt) * _TWOPI
    g2rad = math.sqrt(-2.0 * math.log(1.0 - uniform(mt)))
    kept[0] = math.sin(x2pi) * g2rad
    mt[_KEPT] = _U(1)
    return 0.0 + math.cos(x2pi) * g2rad * 1.0
