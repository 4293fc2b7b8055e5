"""FMU glue of the flexible-joint robot (eq. ``sys``)."""
from ..fmi_glue import Causality, GlueSlave, Status
from ..numerics import Tolerances, dopri5_integrate
from . import flexjoint


class FlexJointPlant(GlueSlave):
    description = "Two-link planar robot with flexible joints (Quanser), port-Hamiltonian model"
    feedthrough = flexjoint.FEEDTHROUGH

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_parameters(*flexjoint.FMU_PARAMETERS)
        self.declare_signals(flexjoint.INPUTS, Causality.input)
        self.x = [0.0] * 8
        self.h_next = 1e-3
        self.faulted = False  # a step applied a non-finite command: output fault = 1 from then on
        self.state_attributes += ["x", "h_next", "faulted"]
        self.finite_attributes |= {"x", "h_next"}
        self._off = ()  # the commands that were off in the last step (a warning when one turns off)
        self._P, self._tol = flexjoint.PlantParameters(), Tolerances()
        self.declare_signals(flexjoint.OUTPUTS, Causality.output)

    def commands(self):
        return self.i_m1, self.i_m2

    def compute_outputs(self):
        return flexjoint.outputs(self._P, self.x, self.commands(), self.faulted)

    def configure(self):
        self._P = self.build_parameters(flexjoint.PlantParameters)
        self._tol = self.build_parameters(Tolerances)
        self.x = self.build_parameters(flexjoint.InitialState).state(self._P)

    def derived(self, values):
        self.build_parameters(flexjoint.InitialState, values)
        return {"_P": self.build_parameters(flexjoint.PlantParameters, values),
                "_tol": self.build_parameters(Tolerances, values), "_off": ()}

    def advance(self, current_time, step_size):
        i_m = self.commands()
        off = flexjoint.non_finite_commands(i_m)
        for name, value in off:
            if name not in self._off:
                self.log(f"t = {current_time!r}: input {name} = {value!r} is not a finite current command:"
                         f" its motor is off (zero torque); output fault = 1", Status.warning)
        tau = flexjoint.motor_torque(self._P, *i_m)
        f = lambda x: flexjoint.derivatives(self._P, x, tau)  # noqa: E731
        x, h_next = dopri5_integrate(f, self.x, step_size, self._tol.rtol, self._tol.atol, self.h_next)
        values = {"x": x, "h_next": h_next, "faulted": self.faulted or bool(off), "_off": tuple(n for n, _ in off)}
        return values, Status.warning if off else Status.ok
