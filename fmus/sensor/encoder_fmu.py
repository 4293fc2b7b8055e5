"""FMU glue of the incremental encoders (:mod:`fmus.sensor.encoder`).

The outputs are direct feedthrough: computed from the current inputs when
read, once per change of the inputs or the state. The FMU state holds the
start angles, the noise samples of the current communication point and the
noise generator's state, as the JSON text of ``random.Random.getstate()``.
"""
import json
import math
import random

from ..faults import StateError
from ..glue.slave import Causality, GlueSlave, Status
from . import encoder


class Encoder(GlueSlave):
    description = "Incremental encoders of the four angles: quantisation, Gaussian noise, offset"
    feedthrough = encoder.FEEDTHROUGH

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_parameters(*encoder.FMU_PARAMETERS)
        self.declare_signals(encoder.INPUTS, Causality.input)
        self._P = encoder.EncoderParameters()
        self._rng = encoder.noise_generator(self._P.seed)
        self.noise = encoder.standard_normals(self._rng)  # n_k, drawn at t_k (see the equations' docstring)
        self.q_start = [0.0] * len(encoder.INPUTS)
        self.started = False  # q_start latched by the first doStep; until then it follows the inputs
        self.state_attributes += ["noise", "q_start", "started", "rng_state"]
        self.finite_attributes.add("noise")
        self.declare_signals(encoder.OUTPUTS, Causality.output)

    @property
    def rng_state(self):
        """The noise generator's state as JSON text (the FMU state is JSON); :meth:`derived` restores it."""
        return json.dumps(self._rng.getstate())

    def angles(self):
        return [getattr(self, s.name) for s in encoder.INPUTS]

    def compute_outputs(self):
        q = self.angles()
        return encoder.outputs(self._P, q, self.q_start if self.started else q, self.noise)

    def configure(self):
        self._P = self.build_parameters(encoder.EncoderParameters)
        self._rng = encoder.noise_generator(self._P.seed)
        self.noise = encoder.standard_normals(self._rng)

    def derived(self, values):
        return {"_P": self.build_parameters(encoder.EncoderParameters, values),
                "_rng": _generator(values["rng_state"])}

    def advance(self, current_time, step_size):
        rng = random.Random()
        rng.setstate(self._rng.getstate())  # a copy: the step takes effect all at once, or not at all
        q_start = self.q_start if self.started else self.angles()
        return {"noise": encoder.standard_normals(rng), "_rng": rng, "q_start": list(q_start),
                "started": True}, Status.ok


def _generator(text):
    """The generator whose state :attr:`Encoder.rng_state` saved as ``text``; StateError if it is none."""
    try:
        version, internal, gauss_next = json.loads(text)
        if not (gauss_next is None or isinstance(gauss_next, float) and math.isfinite(gauss_next)):
            raise ValueError(f"gauss_next = {gauss_next!r} is neither null nor a finite number")
        rng = random.Random()
        rng.setstate((version, tuple(internal), gauss_next))  # checks the version and the 625 words
    except (TypeError, ValueError, OverflowError) as error:
        raise StateError(f"rng_state is not a state of random.Random: {error}") from None
    return rng
