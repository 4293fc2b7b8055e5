"""Direct feedthrough: each FMU declares it in its model description (FMI 2.0 and 3.0), and it is true."""
import math

import pytest
from fmpy import read_model_description

from fmus.signals import checked_feedthrough, names
from orchestrator.cosim.instance import FmuInstance
from orchestrator.registry import MODELS

FMI_VERSIONS = (2, 3)

#: Per model, a value of every input, in declaration order. The saturated laws sit near their set
#: point (-1, 1), where tanh is not flat; the motor angles are off it by unequal amounts, so that a
#: shift of +0.1 changes the even potentials; the plant's commands stay inside its 1.2 A limit.
BASELINE = {
    "FlexJointPlant": {"i_m1": 0.3, "i_m2": -0.2},
    "PiPbc": {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96,
              "dq_l1": 0.1, "dq_l2": -0.2, "dq_m1": 0.05, "dq_m2": 0.1},
    "SatPbc": {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96},
    "SatIntPbc": {"q_l1": -0.9, "q_l2": 1.1, "q_m1": -1.03, "q_m2": 0.96},
    "Encoder": {"q_l1_true": 0.3, "q_l2_true": -0.2, "q_m1_true": 0.1, "q_m2_true": 0.4},
}
#: Parameters under which each model is observed (default: its defaults alone). One model description serves
#: every parameter value, so it declares the union: the PI-PBC's velocities read its rate inputs when
#: measured and its angles when estimated; the plant's motors are stuck, so that their friction shows that it
#: balances the command.
VARIANTS = {"PiPbc": [{"velocity_source": source} for source in ("measured", "difference", "filtered")],
            "FlexJointPlant": [{"F_s1": 0.5, "F_c1": 0.4, "F_s2": 0.5, "F_c2": 0.4}]}
#: Changes beyond a shift of each input: a non-finite command sets the plant's fault at once.
EXTRA_CHANGES = {"FlexJointPlant": [("i_m1", math.nan), ("i_m2", math.nan)]}


@pytest.fixture(scope="module")
def fmu_of(fmu_paths, fmu3_root):
    """``(model, fmi) -> path`` of the session's FMI 2.0 and FMI 3.0 builds."""
    return lambda model, fmi: fmu_paths[model] if fmi == 2 else fmu3_root / "fmi3" / f"{model}.fmu"


def changes(model):
    """The input changes to try one at a time: ``(input name, new value)``."""
    return [(name, value + 0.1) for name, value in BASELINE[model].items()] + EXTRA_CHANGES.get(model, [])


def test_a_declaration_must_name_every_output_and_only_inputs():
    assert checked_feedthrough({"b": ("v", "u"), "a": ()}, ["u", "v"], ["a", "b"]) == {"a": (), "b": ("u", "v")}
    with pytest.raises(ValueError, match=r"missing \['b'\], not outputs \['c'\]"):
        checked_feedthrough({"a": (), "c": ()}, ["u"], ["a", "b"])
    with pytest.raises(ValueError, match=r"output a is declared to depend on \['y'\], which are not inputs"):
        checked_feedthrough({"a": ("y",)}, ["u"], ["a"])


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
@pytest.mark.parametrize("model", list(MODELS))
def test_model_description_lists_exactly_the_declared_inputs(fmu_of, model, fmi):
    declared = MODELS[model].feedthrough
    md = read_model_description(str(fmu_of(model, fmi)), validate=True)
    assert md.fmiVersion.startswith(str(fmi))
    assert [u.variable.name for u in md.outputs] == list(declared)
    for unknown in md.outputs:
        expected = declared[unknown.variable.name]
        assert unknown.dependencies is not None, unknown.variable.name  # absent: it depends on every input
        assert tuple(v.name for v in unknown.dependencies) == expected, unknown.variable.name  # ascending too
        assert all(v.causality == "input" for v in unknown.dependencies)
        assert unknown.dependenciesKind == (["dependent"] * len(expected) if expected else None)
    assert md.initialUnknowns == []  # every output is initial=exact: no second list of dependencies to agree


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
@pytest.mark.parametrize("model", list(MODELS))
def test_declared_feedthrough_is_what_the_fmu_computes(fmu_of, model, fmi):
    """Change one input, read without a step: what changes is declared, and every declared pair shows.

    "Shows" under at least one of the model's :data:`VARIANTS`; under each, nothing undeclared changes.
    """
    declared = MODELS[model].feedthrough
    outputs, baseline = list(declared), BASELINE[model]
    assert list(baseline) == list(names(MODELS[model].input_signals))
    shown = set()
    for parameters in VARIANTS.get(model, [{}]):
        with FmuInstance(fmu_of(model, fmi), f"{model}_feedthrough") as fmu:
            fmu.initialize(parameters)
            for stepped in (False, True):  # at the start, then after a step (states moved, the encoder counts)
                fmu.set(list(baseline), list(baseline.values()))
                if stepped:
                    fmu.step(0.0, 0.01)
                for name, value in changes(model):
                    fmu.set(list(baseline), list(baseline.values()))
                    before = fmu.get(outputs)
                    fmu.set([name], [value])
                    changed = {o for o, b, a in zip(outputs, before, fmu.get(outputs)) if a != b}
                    assert all(name in declared[o] for o in changed), \
                        f"{parameters}: {name} = {value} changed {sorted(changed)}"
                    shown |= {(o, name) for o in changed}
    assert shown == {(o, i) for o, inputs in declared.items() for i in inputs}
