"""FMU glue of the flexible-joint robot (eq. ``sys``)."""
from ..fmi_glue import Causality, GlueSlave, Status
from ..numerics import Tolerances, dopri5_integrate
from . import flexjoint


class FlexJointPlant(GlueSlave):
    description = "Two-link planar robot with flexible joints (Quanser), port-Hamiltonian model"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_parameters(*flexjoint.FMU_PARAMETERS)
        self.declare_signals(flexjoint.INPUTS, Causality.input)
        self.x = [0.0] * 8
        self.h_next = 1e-3
        self.state_attributes += ["x", "h_next"]
        self.finite_attributes |= {"x", "h_next"}
        self._P, self._tol = flexjoint.PlantParameters(), Tolerances()
        self.declare_signals(flexjoint.OUTPUTS, Causality.output, getter=lambda k: self.outputs()[k])

    def commands(self):
        return self.i_m1, self.i_m2

    def outputs(self):
        i_m = self.commands()
        return self.output_values((self._revision, *i_m), lambda: flexjoint.outputs(self._P, self.x, i_m))

    def configure(self):
        self._P = self.build_parameters(flexjoint.PlantParameters)
        self._tol = self.build_parameters(Tolerances)
        self.x = self.build_parameters(flexjoint.InitialState).state(self._P)

    def derived(self, values):
        self.build_parameters(flexjoint.InitialState, values)
        return {"_P": self.build_parameters(flexjoint.PlantParameters, values),
                "_tol": self.build_parameters(Tolerances, values)}

    def advance(self, current_time, step_size):
        tau = flexjoint.motor_torque(self._P, *self.commands())
        f = lambda x: flexjoint.derivatives(self._P, x, tau)  # noqa: E731
        x, h_next = dopri5_integrate(f, self.x, step_size, self._tol.rtol, self._tol.atol, self.h_next)
        return {"x": x, "h_next": h_next}, Status.ok
