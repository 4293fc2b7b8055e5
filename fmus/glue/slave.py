"""GlueSlave, the base of every FMU class: the runtime's slave with the glue's mixins.

Each mixin does one job (see :mod:`fmus.glue`); :meth:`GlueSlave.__init__` sets up the
attributes they share, in one place, and GlueSlave's own dict holds their methods too, so that
looking one up costs what it did before the split (see the end of this file). The runtime's C++
layer also corrupts the host's heap at exit unless its interpreter guard is released first; each
instance arranges that with :func:`fmus.runtime_state.release_at_exit`.
"""
from .. import fmi_backend as fmi
from .. import runtime_state
from .access import ValueAccess
from .calls import FmiCalls
from .declarations import Declarations
from .description import ModelDescription
from .outputs import OutputCache
from .sigint import guard_sigint
from .state import FmuState

#: The runtime's enumerations, for the FMU classes.
Causality, Status = fmi.Causality, fmi.Status


class GlueSlave(ValueAccess, FmiCalls, FmuState, OutputCache, Declarations, ModelDescription, fmi.Slave):
    """Base slave: declaration helpers, units, output groups, complete FMU state, and FMI calls that never raise."""

    author = "flexcosim"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        runtime_state.release_at_exit(self.resources)  # else the host's exit can corrupt its heap
        guard_sigint()
        self.state_attributes = []
        self.finite_attributes = {"now"}  # state attributes that must be finite in a restored state
        self._units = []
        self._output_names = []
        self.failure = ""
        self.mode = "instantiated"  # then "initialization", "stepping", "terminated"
        self.now = 0.0  # the current communication point [s]
        self.state_attributes.append("now")
        self.interrupted = False  # a KeyboardInterrupt arrived inside one of this instance's FMI calls
        self._pending = ""  # the call it arrived in, until a doStep has reported it
        self._outputs = None  # the outputs, once a read has computed some after a change (see OutputCache.output)
        self._uncomputed = set()  # the output groups whose values in _outputs are placeholders
        self._output_index = {}  # value reference -> position of each output
        self._input_index = {}  # value reference -> name of each input (of declare_signals)
        self._read_plans = {}  # tuple of value references -> (their groups, their positions), or ()
        self._write_plans = {}  # tuple of value references -> their input names, or () (see access)
        self._nonfinite = set()  # outputs last seen non-finite (logged when they become so)
        self._revision = 0  # bumped whenever the internal state changes
        fmi.declare_time(self)
        if "time" in self.state_attributes:
            self.finite_attributes.add("time")


# A lookup that misses the interpreter's method cache searches the classes' dicts in MRO order, and some miss on
# every sample: the runtime looks each call up by a name string that it makes anew (doStep, the Real getter and
# setter), and names whose cache slots collide evict each other (seen for _output_layout and _floats). So
# GlueSlave's own dict holds every method of its mixins, found where the search found it before the split
# (bench_fmus --instructions: with only the runtime's three calls here, SatPbc took 0.8 % more per sample).
for _mixin in GlueSlave.__mro__[1:GlueSlave.__mro__.index(fmi.Slave)]:
    for _name, _method in vars(_mixin).items():
        if callable(_method) and not _name.startswith("__") and _name not in vars(GlueSlave):
            setattr(GlueSlave, _name, _method)
del _mixin, _name, _method
