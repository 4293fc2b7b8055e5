"""Incremental encoders on the four angles: quantisation, Gaussian noise and an offset.

Channel c (one of q_l1, q_l2, q_m1, q_m2) measures the true angle q, its input
``<c>_true``, and outputs the measured angle y under the plain name ``<c>``:

    step  = 2 pi / N_c
    count = floor((q - q_start) / step)
    y     = q_start + count step + (offset_c + std_c n_k)

With N_c = 0 the channel does not round: y = q + (offset_c + std_c n_k); an
error term that is exactly 0 is not added, so an ideal channel (N_c = 0,
std_c = 0, offset_c = 0) passes its input through bit for bit.

=========  ==================================================  ==========
symbol     meaning                                             unit
=========  ==================================================  ==========
q          true angle (the plant's output)                     rad
y          measured angle                                      rad
N_c        resolution, counts per revolution (0: ideal)        1
step       angle of one count                                  rad
q_start    the angle the encoder counts from                   rad
count      the encoder's counter, floor: -1 just below q_start  1
offset_c   constant offset (a calibration error)               rad
std_c      standard deviation of the noise                     rad
n_k        standard normal sample of communication point t_k   1
=========  ==================================================  ==========

The count rounds towards -inf, as an incremental encoder's counter does
(it steps when an edge is crossed): every angle of [q_start + k step,
q_start + (k + 1) step) reads q_start + k step, on either side of q_start.
The bounds are evaluated as floating-point numbers, so that an angle on a
boundary, q = q_start + k step, reads itself although the division
(q - q_start) / step may round it to just below k.
An input whose count is not finite (NaN, +-inf) passes through unrounded.

**Start position.** q_start is the true angle the encoder held at the first
sample: the input over the first ``doStep`` after initialisation. Until that
step q_start follows the input (count 0, y = q plus the error), so a master
that samples at the start time, then steps, reads count 0 there and counts
from that angle afterwards. A calibration error is what ``offset_c`` models.

**Noise.** One standard normal sample per channel (independent channels) is
drawn at each communication point from ``random.Random(seed)``, in channel
order: n_0 at ``exitInitializationMode``, n_{k+1} by the ``doStep`` that ends
at t_{k+1}. It stays fixed until the next ``doStep``: every read at t_k, and
every change of the inputs there, sees the same n_k. Samples are drawn
whatever std_c is, so a seed gives the same n_k for every set of std_c.
"""
import dataclasses
import math
import random

from ..parameters import param, require, require_finite, require_whole
from ..signals import ANGLES, Signal, names, true

#: The encoder's signal interface: the true angles in, the measured angles out (the controllers' inputs).
INPUTS = true(ANGLES)
OUTPUTS = tuple(Signal(s.name, s.unit, f"{s.description}, as the encoder measures it from {t.name}")
                for s, t in zip(ANGLES, INPUTS))
CHANNELS = names(ANGLES)
#: Direct feedthrough of :func:`outputs`: each measured angle depends at the same instant on its own
#: channel's true angle alone (until the first step, q_start is that input too).
FEEDTHROUGH = {out.name: (true_angle.name,) for out, true_angle in zip(OUTPUTS, INPUTS)}
#: The parameter names of each kind, in channel order.
COUNTS = tuple(f"counts_{c}" for c in CHANNELS)
NOISE_STDS = tuple(f"noise_std_{c}" for c in CHANNELS)
OFFSETS = tuple(f"offset_{c}" for c in CHANNELS)
#: Counts per revolution of the Quanser robot's quadrature encoders.
QUANSER_COUNTS = 4096.0


def _check(self):
    require_whole(self, COUNTS + ("seed",))
    require(self, NOISE_STDS, positive=False)
    require_finite(self, OFFSETS)
    for stem, fields in (("counts", COUNTS), ("noise_stds", NOISE_STDS), ("offsets", OFFSETS)):
        object.__setattr__(self, stem, tuple(getattr(self, name) for name in fields))  # what the equations read


EncoderParameters = dataclasses.make_dataclass(
    "EncoderParameters",
    [(f"counts_{c}", float, param(QUANSER_COUNTS, "1", f"Resolution of the {c} encoder in counts per revolution,"
                                                       " a whole number (0: ideal, no rounding)", minimum=0.0))
     for c in CHANNELS]
    + [(f"noise_std_{c}", float, param(0.0, "rad", f"Standard deviation of the Gaussian noise on {c} (>= 0)",
                                       minimum=0.0))
       for c in CHANNELS]
    + [(f"offset_{c}", float, param(0.0, "rad", f"Constant offset added to {c}")) for c in CHANNELS]
    + [("seed", float, param(0.0, "1", "Seed of the noise generator random.Random(seed), a whole number",
                                  minimum=0.0))],
    frozen=True,
    namespace={"__doc__": "Resolution, noise and offset of each channel, and the noise generator's seed.",
               "__module__": __name__, "__post_init__": _check},
)

#: The Encoder FMU's parameters, in the order it declares them.
FMU_PARAMETERS = (EncoderParameters,)


def channel(P, c):
    """The parameters of one channel.

    Parameters
    ----------
    P : EncoderParameters
    c : str
        A name of :data:`CHANNELS`.

    Returns
    -------
    tuple of float
        ``(counts, noise_std, offset)`` of that channel.
    """
    i = CHANNELS.index(c)
    return P.counts[i], P.noise_stds[i], P.offsets[i]


def quantise(q, q_start, counts):
    """The angle an incremental encoder of ``counts`` counts per revolution reads at ``q``, counting from ``q_start``.

    Parameters
    ----------
    q : float
        The true angle [rad].
    q_start : float
        The angle the count starts from [rad] (count 0).
    counts : float
        Counts per revolution, a whole number; 0 does not round.

    Returns
    -------
    float
        ``y = q_start + floor((q - q_start) / step) step`` with ``step = 2 pi / counts``, the count
        chosen so that ``y <= q < q_start + (count + 1) step`` hold as evaluated in floating point;
        ``q`` itself for ``counts = 0`` or a count that is not finite.
    """
    if counts == 0.0:
        return q
    step = 2.0 * math.pi / counts
    ratio = (q - q_start) / step
    if not math.isfinite(ratio):
        return q
    count = math.floor(ratio)
    # the division rounds: an angle on a boundary, q = q_start + k step, may give k - 1 or k + 1 - ulp
    count += (q_start + (count + 1) * step <= q) - (q_start + count * step > q)
    return q_start + count * step


def outputs(P, q, q_start, noise):
    """Every output of :data:`OUTPUTS`, in order: the measured angles.

    Parameters
    ----------
    P : EncoderParameters
    q : sequence of float
        The true angles, in the order of :data:`INPUTS` [rad].
    q_start : sequence of float
        The angles each channel counts from [rad].
    noise : sequence of float
        The standard normal samples n_k of this communication point, one per channel.

    Returns
    -------
    tuple of float
        ``quantise(q, q_start, counts) + (offset + noise_std n_k)`` per channel, the error added only
        where it is not 0.
    """
    return (_measured(P.counts[0], P.noise_stds[0], P.offsets[0], q[0], q_start[0], noise[0]),
            _measured(P.counts[1], P.noise_stds[1], P.offsets[1], q[1], q_start[1], noise[1]),
            _measured(P.counts[2], P.noise_stds[2], P.offsets[2], q[2], q_start[2], noise[2]),
            _measured(P.counts[3], P.noise_stds[3], P.offsets[3], q[3], q_start[3], noise[3]))


def _measured(counts, std, offset, q, q_start, n):
    """One channel's measured angle: its count, plus the error where the error is not 0."""
    y, error = quantise(q, q_start, counts), offset + std * n
    return y + error if error else y  # an ideal channel: y itself, even for q = -0.0


def noise_generator(seed):
    """The noise generator of a seed.

    Parameters
    ----------
    seed : float
        A whole number (the ``seed`` parameter).

    Returns
    -------
    random.Random
        ``random.Random(int(seed))``: the same seed, the same samples.
    """
    return random.Random(int(seed))


def standard_normals(rng):
    """The noise samples of one communication point: one standard normal per channel, in channel order.

    Parameters
    ----------
    rng : random.Random
        The generator; it advances by the draws.

    Returns
    -------
    list of float
    """
    return [rng.gauss(0.0, 1.0) for _ in CHANNELS]
