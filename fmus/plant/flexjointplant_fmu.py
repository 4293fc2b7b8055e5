"""FMU glue of the flexible-joint robot (eq. ``sys``, with motor friction and the amplifier's dead zone)."""
from ..glue.slave import Causality, GlueSlave, Status
from ..numerics import Tolerances
from ..signals import ANGLES, RATES
from . import flexjoint, motion


class FlexJointPlant(GlueSlave):
    description = "Two-link planar robot with flexible joints (Quanser), port-Hamiltonian model"
    feedthrough = flexjoint.FEEDTHROUGH

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_parameters(*flexjoint.FMU_PARAMETERS)
        self.declare_signals(flexjoint.INPUTS, Causality.input)
        self.x = [0.0] * 8
        self.h_next = 1e-3
        self.motor_mode = list(flexjoint.FREE)  # per motor: 0.0 stuck, +-1.0 slipping that way (friction.STUCK)
        self.faulted = False  # a step applied a non-finite command: output fault = 1 from then on
        self.state_attributes += ["x", "h_next", "motor_mode", "faulted"]
        self.finite_attributes |= {"x", "h_next", "motor_mode"}
        self._off = ()  # the commands that were off in the last step (a warning when one turns off)
        self._torques = (None, None, None, None)  # (P, i_m1, i_m2, tau) of the last torques (see torques)
        self._P, self._tol = flexjoint.PlantParameters(), Tolerances()
        self.declare_signals(flexjoint.OUTPUTS, Causality.output)

    def commands(self):
        return self.i_m1, self.i_m2

    def compute_outputs(self):
        i_m = self.commands()
        return flexjoint.outputs(self._P, self.x, i_m, self.faulted, self.motor_mode, self.torques(i_m))

    def output_groups(self):
        return ((len(ANGLES), self.angles), (len(RATES), self.rates),
                (len(flexjoint.OUTPUTS) - len(flexjoint.MEASURED), self.derived_outputs))

    def angles(self):
        return self.x[0:4]

    def rates(self):
        return flexjoint.velocities(self._P, self.x)

    def derived_outputs(self):
        i_m = self.commands()
        return flexjoint.derived_outputs(self._P, self.x, i_m, self.faulted, self.motor_mode, self.torques(i_m))

    def torques(self, i_m):
        """:func:`flexjoint.motor_torque` of the commands ``i_m``, once per command values and parameters.

        A step and the outputs after it see the same commands (the very objects that set_real stored),
        so the torques the step applied serve the outputs as they are. A memo, not FMU state: it holds
        the command objects it was computed from, so an identity match is a match of values.
        """
        last = self._torques
        if last[0] is self._P and last[1] is i_m[0] and last[2] is i_m[1]:
            return last[3]
        tau = flexjoint.motor_torque(self._P, *i_m)
        self._torques = (self._P, *i_m, tau)
        return tau

    def configure(self):
        self._P = self.build_parameters(flexjoint.PlantParameters)
        self._tol = self.build_parameters(Tolerances)
        self.x = self.build_parameters(flexjoint.InitialState).state(self._P)
        tau = flexjoint.motor_torque(self._P, *self.commands())  # at rest with |T| <= F_s: stuck
        self.motor_mode = flexjoint.settled_mode(self._P, self.x, tau, flexjoint.FREE)

    def derived(self, values):
        self.build_parameters(flexjoint.InitialState, values)
        P = self.build_parameters(flexjoint.PlantParameters, values)
        flexjoint.check_mode(P, values["x"], values["motor_mode"])
        return {"_P": P, "_tol": self.build_parameters(Tolerances, values), "_off": ()}

    def advance(self, current_time, step_size):
        i_m = self.commands()
        off = flexjoint.non_finite_commands(i_m)
        for name, value in off:
            if name not in self._off:
                self.log(f"t = {current_time!r}: input {name} = {value!r} is not a finite current command:"
                         f" its motor is off (zero torque); output fault = 1", Status.warning)
        tau = self.torques(i_m)
        x, h_next, mode = motion.step(self._P, self.x, tau, self.motor_mode, step_size, self._tol, self.h_next)
        values = {"x": x, "h_next": h_next, "motor_mode": mode, "faulted": self.faulted or bool(off),
                  "_off": tuple(n for n, _ in off) if off else ()}
        return values, Status.warning if off else Status.ok
