"""The loop of a scenario's system as the linear analysis sees it: its path, its delays, what is left out.

The analysis linearises one loop: the component ``plant``, the component
``controller`` (a registered law) and, on the measurement path between them,
any number of registered sensors (the Encoder). The connections are expanded
as the master expands them (:func:`orchestrator.cosim.system.links`), from
the models' declared signals instead of FMU instances, and each controller
input is followed back, through the sensors, to the plant output of its name.
What the master does at each instant is defined in :mod:`orchestrator.cosim.master`;
here it becomes the settings of :func:`orchestrator.analysis.sampled_loop.sampled_loop`:

=================  ==================================================================  =======
setting            from the scenario                                                   unit
=================  ==================================================================  =======
command delay D    ``delay_steps`` of the connections controller -> plant (default     samples
                   ``master.delay_steps``), counted in the controller's steps
measurement        per channel, each connection's ``delay_steps`` times its source's   samples
delay D_y          step, over the controller step; under ``jacobi`` one sample more
                   per sensor on the path (its output depends directly on its input,
                   so at t_k it gives what it was set at t_{k-1})
computation        ``[controller.timing] computation_delay``                           step
delay d
=================  ==================================================================  =======

A sensor is unity gain in the linearisation: an Encoder's quantisation, noise
and offset are nonlinear or random. They are listed in ``left_out`` (only what
the scenario has), as are the plant's motor friction and amplifier dead zone
(not smooth at the equilibrium, where the motors rest and the command is 0;
the plant is linearised without them) and the controller's jitter and dropped
samples.

Refused, because the sampled loop cannot represent them exactly:

- a component that is neither the plant, the controller nor a registered sensor;
- a plant command that does not come from the controller output of its name, or a
  controller input that does not come, through sensors, from the plant output of its name;
- commands, or measured channels, with different delays;
- a component on the loop whose step does not divide the controller step (it would not
  communicate at every controller sample: a multi-rate loop), a delay that
  is not a whole number of controller steps, and under ``jacobi`` a sensor whose step is
  not the controller's (its lag of one own step would be a fraction of a sample);
- a ``timing`` table on any component but the controller;
- a controller that estimates its velocities from past samples (the PI-PBC's
  ``velocity_source`` other than ``"measured"``): a discrete-time state that the
  linearised law does not have.
"""
import dataclasses

from fmus import signals
from fmus.plant import flexjoint
from fmus.sensor import encoder

from ..errors import ScenarioError
from ..cosim.system import links


@dataclasses.dataclass(frozen=True)
class Loop:
    """The timing of the scenario's loop, in the terms of :func:`orchestrator.analysis.sampled_loop.sampled_loop`.

    Attributes
    ----------
    command_delay : int
        D, whole controller samples between computing a command and applying it.
    measurement_delay : int
        D_y, whole controller samples between the plant's output and the controller's input.
    computation_delay : float
        d in [0, 1), the fraction of a controller step after which a command takes effect.
    sensors : tuple of str
        The sensors on the measurement path, taken as unity gain, in the order they are met.
    left_out : tuple of str
        What the linearisation leaves out, one ``"<component>: <effects>"`` per component.
    """

    command_delay: int
    measurement_delay: int
    computation_delay: float
    sensors: tuple
    left_out: tuple


def _encoder_left_out(component, channels):
    """The Encoder's quantisation, noise and offset on ``channels``, as far as its parameters set them."""
    P = component.get(encoder.EncoderParameters)
    counts, stds, offsets = zip(*(encoder.channel(P, c) for c in channels))
    out = []
    resolutions = sorted({n for n in counts if n})
    if len(resolutions) == 1 and all(counts):
        out.append(f"quantisation ({resolutions[0]:g} counts/rev)")
    elif resolutions:  # channels of different resolutions, or some without rounding
        out.append("quantisation (" + "; ".join(
            f"{n:g} counts/rev on {', '.join(c for c, m in zip(channels, counts) if m == n)}" for n in resolutions) + ")")
    if any(stds):
        out.append("noise")
    if any(offsets):
        out.append("offset")
    return out


def _plant_left_out(P):
    """The plant's motor friction and amplifier dead zone, where its parameters give them."""
    out = []
    motors = [f"motor {i}: F_s = {getattr(P, f'F_s{i}'):g}, F_c = {getattr(P, f'F_c{i}'):g} N m" for i in (1, 2)
              if getattr(P, f"F_s{i}") > 0.0]
    if motors:
        out.append(f"friction ({'; '.join(motors)})")
    zones = [f"motor {i}: {getattr(P, f'i_dz{i}'):g} A" for i in (1, 2) if getattr(P, f"i_dz{i}")]
    if zones:
        out.append(f"amplifier dead zone ({'; '.join(zones)})")
    return out


#: The sensor models the analysis takes as unity gain, each output from the one input it depends on
#: directly (``Model.feedthrough``), and what that leaves out: ``f(resolved component, channels)``.
SENSORS = {"Encoder": _encoder_left_out}


class _Declared:
    """A registered model's interface, standing in for its FMU instance in :func:`links`."""

    def __init__(self, model):
        self._names = {"input": signals.names(model.input_signals), "output": signals.names(model.output_signals)}

    def names(self, causality):
        return list(self._names[causality])


def _components(resolved, where):
    """Problems with the system's components: each must be a registered model with its place on the loop."""
    problems = []
    for name, part in resolved.components.items():
        component = resolved.scenario.component(name)
        if part.model is None:
            problems.append(f"{where}: {name}.fmu: {component.fmu!r} is not one of flexcosim's models, "
                            f"whose equations the analysis linearises")
        elif name not in ("plant", "controller") and part.model.name not in SENSORS:
            problems.append(f"{where}: {name}: the analysis linearises a loop of plant, controller and sensors "
                            f"({', '.join(SENSORS)}) between them; {name} is {part.model.name}, a {part.model.kind}")
        if name != "controller" and not component.timing.ideal:
            problems.append(f"{where}: {name}.timing: the analysis models the controller's sampler only")
    source = getattr(resolved.law_parameters, "velocity_source", "measured")
    if source != "measured":
        problems.append(f"{where}: controller.parameters.velocity_source: {source!r} estimates the velocities from "
                        f"past samples, a discrete-time state that the linearised law does not have; the analysis "
                        f"takes them measured (velocity_source = \"measured\")")
    return problems


class _Paths:
    """The expanded connections of a scenario, and the problems met while following them."""

    def __init__(self, resolved):
        scenario = self.scenario = resolved.scenario
        self.where = f"{scenario.source}: connections"
        self.models = {name: part.model for name, part in resolved.components.items()}
        self.by_target = {}
        for link in links(scenario, {name: _Declared(m) for name, m in self.models.items()}):
            self.by_target.setdefault((link.target, link.input), []).append(link)
        self.problems = []

    def source(self, target, variable):
        """The one link into ``target.variable``, or None (a problem noted)."""
        found = self.by_target.get((target, variable), [])
        if len(found) != 1:
            what = "is not connected" if not found else f"is connected {len(found)} times"
            self.problems.append(f"{self.scenario.source}: {target} input {variable!r} {what}")
            return None
        link = found[0]
        if link.output not in signals.names(self.models[link.source].output_signals):
            self.problems.append(f"{self.where}: {link}: {link.source} ({self.models[link.source].name}) has no "
                                 f"output {link.output!r}")
            return None
        return link

    def command_delay(self):
        """D, the one delay of the commands, from the controller outputs of their names."""
        delays = {}
        for name in signals.names(self.models["plant"].input_signals):
            link = self.source("plant", name)
            if link is None:
                continue
            if (link.source, link.output) != ("controller", name):
                self.problems.append(f"{self.where}: {link}: the analysis takes each plant command from the "
                                     f"controller output of its name")
                continue
            delays[name] = link.delay
        return self._one_delay(delays, "commands have different delays")

    def measurement_delay(self):
        """D_y, the one delay of the measured channels, and the sensors' names and outputs on the way."""
        scenario, jacobi = self.scenario, self.scenario.algorithm == "jacobi"
        n_c, h_c = scenario.multiple("controller"), scenario.controller.step
        delays, sensors = {}, {}
        for channel in signals.names(self.models["controller"].input_signals):
            link, samples, seen = self.source("controller", channel), 0, []
            while link is not None:
                n_s, h_s = scenario.multiple(link.source), scenario.component(link.source).step
                if link.delay * n_s % n_c:
                    self.problems.append(f"{self.where}: {link}: {link.delay} x {link.source}.step ({h_s:g} s) = "
                                         f"{link.delay * h_s:g} s is not a whole number of controller steps "
                                         f"({h_c:g} s)")
                    break
                samples += link.delay * n_s // n_c
                if link.source == "plant":
                    if link.output != channel:
                        self.problems.append(f"{self.where}: {link}: the analysis measures controller.{channel} "
                                             f"from the plant output {channel}, not {link.output}")
                    else:
                        delays[channel] = samples
                    break
                model = self.models[link.source]
                if model.kind != "sensor" or link.source in seen:
                    self.problems.append(f"{self.where}: {link}: controller.{channel} must come from the plant, "
                                         f"through sensors only, each once")
                    break
                seen.append(link.source)
                sensors.setdefault(link.source, []).append(link.output)
                samples += 1 if jacobi else 0
                (variable,) = model.feedthrough[link.output]
                link = self.source(link.source, variable)
        why = ", counting one sample per sensor on the path under jacobi" if jacobi else ""
        return self._one_delay(delays, f"measured channels have different delays{why}"), sensors

    def _one_delay(self, delays, what):
        if len(set(delays.values())) > 1:
            listed = "; ".join(f"{d} on {', '.join(n for n, e in delays.items() if e == d)}"
                               for d in sorted(set(delays.values()), reverse=True))
            self.problems.append(f"{self.where}: the {what} ({listed}, in controller steps); the analysis "
                                 f"takes one delay for all of them")
        return next(iter(delays.values()), 0)


def from_scenario(resolved):
    """The loop of a resolved scenario: its delays in controller samples, its sensors, what is left out.

    Parameters
    ----------
    resolved : Resolved
        A scenario with ``plant`` and ``controller`` components of flexcosim's own models
        (:func:`orchestrator.cosim.resolve.resolve`).

    Returns
    -------
    Loop

    Raises
    ------
    ScenarioError
        Listing every reason why the loop cannot be represented exactly (see the module notes):
        each names the component, the connection or the setting, and why.
    """
    scenario = resolved.scenario
    problems = _components(resolved, scenario.source)
    if problems:
        raise ScenarioError(problems)
    timing = scenario.controller.timing
    paths = _Paths(resolved)
    command = paths.command_delay()
    measurement, sensors = paths.measurement_delay()
    n_c, h_c, jacobi = scenario.multiple("controller"), scenario.controller.step, scenario.algorithm == "jacobi"
    for name in ["plant", *sensors]:
        n, h = scenario.multiple(name), scenario.component(name).step
        if n_c % n:
            paths.problems.append(f"{scenario.source}: {name}.step: {h:g} s does not divide controller.step = "
                                  f"{h_c:g} s: {name} would not communicate at every controller sample (a multi-rate "
                                  f"loop), and the analysis models the loop at the controller's rate")
        elif jacobi and name != "plant" and n != n_c:
            paths.problems.append(f"{scenario.source}: {name}.step: under master.algorithm = \"jacobi\", {name} gives "
                                  f"what it was set one step ({h:g} s) before, a lag that is not a whole number of "
                                  f"controller steps ({h_c:g} s)")
    if paths.problems:
        raise ScenarioError(paths.problems)
    plant = _plant_left_out(resolved.plant_parameters)
    left_out = [f"plant: {', '.join(plant)}"] if plant else []
    left_out += [f"{name}: {', '.join(effects)}" for name, outputs in sensors.items()
                 if (effects := SENSORS[resolved.component(name).model.name](resolved.component(name), outputs))]
    effects = ([f"jitter (up to {timing.jitter:g} of a step)"] if timing.jitter else []) + (
        [f"dropped samples (probability {timing.drop_probability:g})"] if timing.drop_probability else [])
    if effects:
        left_out.append(f"controller: {', '.join(effects)}")
    return Loop(command, measurement, timing.computation_delay, tuple(sensors), tuple(left_out))
