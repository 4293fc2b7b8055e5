"""The FMU state: get/setFMUstate of every attribute in ``state_attributes``, and its serialisation.

The runtimes save only registered variables, so the glue saves every attribute named in
``state_attributes`` (integrator memory, internal states...), deep-copied. setFMUstate refuses
anything that is not a state of this FMU (:func:`fmus.faults.checked_state`) and changes the
instance in one ``__dict__.update``. A state that cannot be got or serialised becomes a
:data:`fmus.faults.NOT_A_STATE`, which setFMUstate refuses with its reason.
"""
import copy
import json

from .. import faults
from .. import fmi_backend as fmi
from .sigint import STATIC_INTERRUPTS, entry_point

Status = fmi.Status

#: Serialised in place of a state that cannot be serialised.
_NOT_A_STATE_BLOB = json.dumps({faults.NOT_A_STATE: "serializeFMUstate could not serialize this state"}).encode()


class FmuState:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: get, set, serialise and deserialise the FMU state.

    Its attributes, set up by ``GlueSlave.__init__`` and extended by the FMU classes:
    ``state_attributes`` and ``finite_attributes``.
    """

    _serialized = (None, b"")  # the last (state, bytes) of _fmu_state_to_bytes: its two calls must agree

    def derived(self, values):
        """Attributes that follow from the saved ones, as a dict (hook); may raise ParameterError.

        ``values`` maps every name of ``state_attributes`` to a value; setFMUstate calls this
        before it changes anything, and refuses the state if it raises.
        """
        return {}

    @entry_point
    def _get_fmu_state(self):
        try:
            return {name: copy.deepcopy(getattr(self, name)) for name in self.state_attributes}
        except BaseException as error:
            self._caught("getFMUstate", error)
            return {faults.NOT_A_STATE: f"getFMUstate of {self.instance_name} failed ({error!r})"}

    @entry_point
    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except BaseException as error:
            self._caught("setFMUstate", error)

    def _restore(self, state):
        try:
            values = faults.checked_state(state, self._get_fmu_state(), self.finite_attributes)
            values.update(self.derived(values))
        except Exception as error:  # StateError, ParameterError: change nothing
            self.log(f"setFMUstate refused, {self.instance_name} is unchanged: {error}", Status.error)
            return
        values.update(_revision=self._revision + 1, _outputs=None)
        self.__dict__.update(values)  # the state takes effect here, at once

    @staticmethod
    @entry_point
    def _fmu_state_to_bytes(state):
        try:
            if FmuState._serialized[0] is state:  # the runtime asks for the size, then for the bytes
                return FmuState._serialized[1]
            blob = json.dumps(state).encode("utf-8")
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                STATIC_INTERRUPTS.append("serializeFMUstate")
            blob = _NOT_A_STATE_BLOB
        FmuState._serialized = (state, blob)
        return blob

    @staticmethod
    @entry_point
    def _fmu_state_from_bytes(data):
        try:
            return json.loads(bytes(data).decode("utf-8"))  # setFMUstate checks what it is
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt):
                STATIC_INTERRUPTS.append("deSerializeFMUstate")
            return {faults.NOT_A_STATE: f"the bytes given to deSerializeFMUstate are not a serialized FMU state"
                                        f" ({type(error).__name__}: {error})"}
