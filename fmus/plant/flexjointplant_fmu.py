"""FMU glue of the flexible-joint robot (eq. ``sys``)."""
from ..fmi_glue import Causality, GlueSlave
from ..numerics import dopri5_integrate
from ..parameters import ParameterError
from . import flexjoint

_START = ("q_l1", "q_l2", "q_m1", "q_m2", "dq_l1", "dq_l2", "dq_m1", "dq_m2")
_MEANING = {
    "q_l1": "Link 1 angle",
    "q_l2": "Link 2 angle, relative to link 1",
    "q_m1": "Motor 1 angle (after the gear)",
    "q_m2": "Motor 2 angle (after the gear)",
}


class FlexJointPlant(GlueSlave):
    description = "Two-link planar robot with flexible joints (Quanser), port-Hamiltonian model"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_parameters(flexjoint.PlantParameters)
        for name in _START:
            unit = "rad/s" if name.startswith("dq") else "rad"
            self.declare(f"{name}_0", Causality.parameter, unit, f"Initial value of {name}", start=0.0)
        self.declare("rtol", Causality.parameter, "1", "Relative tolerance of the DOPRI5 integrator", start=1e-10)
        self.declare("atol", Causality.parameter, "1", "Absolute tolerance of the DOPRI5 integrator", start=1e-12)
        for i in (1, 2):
            self.declare(f"i_m{i}", Causality.input, "A", f"Motor {i} current command", start=0.0)
        self.x = [0.0] * 8
        self.h_next = 1e-3
        self.state_attributes += ["x", "h_next"]
        self._P = flexjoint.PlantParameters()
        self._v = (0.0,) * 4
        for k, name in enumerate(_START[:4]):
            self.declare(name, Causality.output, "rad", _MEANING[name], getter=lambda k=k: self.x[k])
        for k, name in enumerate(_START[4:]):
            self.declare(name, Causality.output, "rad/s", f"Rate of the {_MEANING[name[1:]][0].lower()}"
                         f"{_MEANING[name[1:]][1:]}", getter=lambda k=k: self._v[k])
        self.declare("H", Causality.output, "J", "Stored energy H(q, p)",
                     getter=lambda: flexjoint.hamiltonian(self._P, self.x))
        for i in (0, 1):
            self.declare(f"tau_{i + 1}", Causality.output, "N.m", f"Torque applied by motor {i + 1}",
                         getter=lambda i=i: self.torque()[i])

    def torque(self):
        return flexjoint.motor_torque(self._P, self.i_m1, self.i_m2)

    def configure(self):
        self._P = self.build_parameters(flexjoint.PlantParameters)
        if not (self.rtol > 0.0 and self.atol > 0.0):
            raise ParameterError(f"rtol = {self.rtol!r} and atol = {self.atol!r} must be > 0")
        q = [getattr(self, f"{name}_0") for name in _START[:4]]
        v = [getattr(self, f"{name}_0") for name in _START[4:]]
        self.x = q + list(flexjoint.momenta(self._P, q[1], v))
        self._v = flexjoint.velocities(self._P, self.x)

    def after_state_restored(self):
        self._P = self.build_parameters(flexjoint.PlantParameters)
        self._v = flexjoint.velocities(self._P, self.x)

    def advance(self, current_time, step_size):
        tau = self.torque()
        f = lambda x: flexjoint.derivatives(self._P, x, tau)  # noqa: E731
        self.x, self.h_next = dopri5_integrate(f, self.x, step_size, self.rtol, self.atol, self.h_next)
        self._v = flexjoint.velocities(self._P, self.x)
