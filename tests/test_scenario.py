"""Scenario files: the shipped ones, the strict schema, --set overrides and sweep expansion."""
import math
from pathlib import Path

import pytest

from orchestrator.cosim.instance import FmuInstance
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.overrides import parse_assignment
from orchestrator.cosim.scenario import ScenarioError, expand, load, validate

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
BASE = {"name": "t", "stop_time": 1.0, "plant": {"fmu": "FlexJointPlant", "step": 0.001},
        "controller": {"fmu": "SatPbc", "step": 0.002}}


def with_(**changes):
    raw = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        node = raw
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    return raw


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_are_valid_and_use_the_papers_setup(path):
    s = load(path)
    assert s.stop_time == 20.0 and s.plant.step == 0.001 and s.controller.step == 0.001
    params = s.controller.parameters
    assert (params.get("q_ref1", -1.0), params.get("q_ref2", 1.0)) == (-1.0, 1.0)
    assert not any(k.endswith("_0") for k in s.plant.parameters)  # zero initial state


def test_step_study_sweeps_both_observers_over_the_issue_grid():
    runs = expand(load(SCENARIOS / "step_study.toml"))
    steps = sorted({s.controller.step for _, s in runs})
    assert [round(h * 1000) for h in steps] == [1, 2, 5, 10, 12, 14, 16, 20, 50, 100, 200, 500, 600, 1000]
    assert len(runs) == 14 * 2 * 2
    assert {v["controller.parameters.observer_method"] for v, _ in runs} == {"euler", "rk4"}
    assert len({s.name for _, s in runs}) == len(runs)


@pytest.mark.parametrize("raw, message", [
    (with_(stop_tme=3.0), "stop_tme: unknown key \\(did you mean 'stop_time'\\?\\)"),
    (with_(stop_time="20"), "stop_time: must be a finite number, got '20'"),
    (with_(stop_time=0.0), "stop_time: must be > 0"),
    (with_(plant__step=-0.001), "plant.step: must be > 0"),
    (with_(controller__step=0.0015), "controller.step: must be an integer multiple N >= 1 of plant.step"),
    (with_(master__algorithm="gauss"), "master.algorithm: must be one of gauss-seidel, jacobi"),
    (with_(master__delay_steps=-1), "master.delay_steps: must be an integer >= 0"),
    (with_(stop_time=1.0005), "stop_time: must be a whole number of plant steps"),
    (with_(controller__parameters=[1]), "controller.parameters: must be a table"),
    (with_(sweep={"controller.step": 0.01}), "sweep.controller.step: must be a non-empty array"),
    (with_(fmi_version=4), "fmi_version: must be 2 or 3, got 4"),
    (with_(stop_time=1e308), "stop_time: from start_time = 0 s to 1e\\+308 s is inf plant steps of 0.001 s"),
    (with_(controller__step=1e308), "controller.step: must be an integer multiple N >= 1 of plant.step = 0.001 s "
                                    "\\(got ratio inf\\)"),
    (with_(start_time=2.0), "stop_time: must be > 2.0 s, the start_time \\(stop_time is the end time"),
    (with_(start_time=0.0005), "stop_time: must be a whole number of plant steps \\(0.001 s\\) after start_time"),
    (with_(start_time=math.inf), "start_time: must be a finite number, got inf"),
    (with_(master__max_result_bytes=0), "master.max_result_bytes: must be > 0"),
])
def test_schema_errors_name_file_and_key(raw, message):
    with pytest.raises(ScenarioError, match=f"my.toml: {message}"):
        validate(raw, "my.toml")


def test_stop_time_is_the_end_time_and_the_steps_count_from_start_time():
    s = validate(with_(start_time=1.0, stop_time=3.0), "my.toml")
    assert (s.start_time, s.stop_time, s.base_steps) == (1.0, 3.0, 2000)
    assert validate(with_(start_time=-0.5), "my.toml").base_steps == 1500


def test_non_finite_parameters_go_to_the_parameter_checks(fmu_dir):
    lifted = resolve(load(SCENARIOS / "paper_c1.toml", ["plant.parameters.i_max1=inf"]))
    assert lifted.plant_parameters.i_max1 == math.inf and lifted.plant.values["i_max1"] == math.inf
    with FmuInstance(lifted.scenario.fmu_path("plant", fmu_dir), "plant") as plant:
        plant.initialize(lifted.plant.values)
        plant.set(["i_m1", "i_m2"], [5.0, 5.0])
        plant.step(0.0, 1e-3)
        assert plant.get(["tau_1", "tau_2"]) == [5.0, 1.2]  # motor 1 unclipped, motor 2 at the default limit
    for value, message in (("nan", "i_max1 = nan must be > 0"), ("-inf", "i_max1 = -inf must be > 0")):
        with pytest.raises(ScenarioError, match=f"plant.parameters.i_max1: FlexJointPlant \\(plant\\): .*{message}"):
            resolve(load(SCENARIOS / "paper_c1.toml", [f"plant.parameters.i_max1={value}"]))
    with pytest.raises(ScenarioError, match="plant.parameters.a1: .*a1 = inf must be finite"):
        resolve(load(SCENARIOS / "paper_c1.toml", ["plant.parameters.a1=inf"]))


def test_all_problems_are_reported_at_once():
    with pytest.raises(ScenarioError) as error:
        validate(with_(stop_time=-1.0, plant__fmu=3, master__algorithm="x"), "my.toml")
    assert len(error.value.problems) == 3


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x\n")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load(bad)


@pytest.mark.parametrize("text, expected", [
    ("controller.step=0.016", ("controller.step", 0.016)),
    ("controller.parameters.observer_method=euler", ("controller.parameters.observer_method", "euler")),
    ("stop_time=5", ("stop_time", 5)),
    ('name="x y"', ("name", "x y")),
    ("sweep.controller.step=[0.1, 0.2]", ("sweep.controller.step", [0.1, 0.2])),
])
def test_set_values_are_toml_and_bare_words_are_strings(text, expected):
    assert parse_assignment(text) == expected


@pytest.mark.parametrize("text", ["controller.step", "=3", "controller..step=1", "stop_time=[1,", "a=b c"])
def test_malformed_set_is_an_error(text):
    with pytest.raises(ScenarioError, match="--set"):
        parse_assignment(text)


def test_set_overrides_are_validated_like_the_file():
    path = SCENARIOS / "paper_c1.toml"
    s = load(path, ["controller.step=0.016", "controller.parameters.observer_method=euler", "stop_time=5"])
    assert (s.controller.step, s.stop_time, s.controller.parameters["observer_method"]) == (0.016, 5.0, "euler")
    with pytest.raises(ScenarioError, match="controller.step: must be an integer multiple"):
        load(path, ["controller.step=0.0105"])


def test_sweep_is_the_cartesian_product_in_order():
    raw = with_(sweep={"controller.step": [0.001, 0.004], "master.delay_steps": [0, 1, 2]})
    runs = expand(validate(raw, "s.toml"))
    assert [(v["controller.step"], v["master.delay_steps"]) for v, _ in runs] == [
        (a, b) for a in (0.001, 0.004) for b in (0, 1, 2)]
    assert [(s.controller.step, s.delay_steps) for _, s in runs] == [
        (v["controller.step"], v["master.delay_steps"]) for v, _ in runs]
    assert runs[4][1].name == "t-004"


@pytest.mark.parametrize("sweep, message", [
    ({"controller.step": [0.001, 1e308]}, "s.toml [sweep run 1]: controller.step: must be an integer multiple"),
    ({"controller.step": [0.001, -0.001]}, "s.toml [sweep run 1]: controller.step: must be > 0"),
    ({"plant.step.x": [1]}, "s.toml [sweep run 0]: plant.step.x: plant.step is not a table"),
])
def test_a_bad_sweep_value_names_its_run(sweep, message):
    with pytest.raises(ScenarioError) as error:
        expand(validate(with_(sweep=sweep), "s.toml"))
    assert len(error.value.problems) == 1 and message in error.value.problems[0]


@pytest.mark.parametrize("name", [".hidden", "-x", "a/b", "x y"])
def test_a_name_that_would_make_odd_files_is_refused(name):
    with pytest.raises(ScenarioError, match=r"name: may hold only letters, digits"):
        validate({**BASE, "name": name}, "t.toml")


def test_a_set_on_a_swept_key_is_refused():
    with pytest.raises(ScenarioError, match=r"step_study.toml: --set controller.step: this key is swept"):
        load(SCENARIOS / "step_study.toml", ["controller.step=0.1"])


def test_a_bundle_axis_sets_its_keys_together_before_the_plain_keys():
    """[[sweep.<axis>]] entries: each sets several keys at once (even a whole component), named by its label."""
    pi = {"fmu": "PiPbc", "step": 0.001, "parameters": {"K_I1": 2.0}}
    raw = with_(sweep={"controller.step": [0.001, 0.002],
                       "law": [{"label": "pi", "controller": pi},
                               {"label": "c1", "controller.parameters.alpha_l1": 0.5, "plant.step": 0.0005}]})
    runs = expand(validate(raw, "my.toml"))
    assert [values for values, _ in runs] == [{"controller.step": h, "law": law}
                                              for h in (0.001, 0.002) for law in ("pi", "c1")]
    second_pi = runs[2][1]
    assert second_pi.component("controller").fmu == "PiPbc"
    assert second_pi.component("controller").step == 0.002  # the plain key after the bundle's whole table
    assert second_pi.component("controller").parameters == {"K_I1": 2.0}
    c1 = runs[1][1]
    assert c1.component("controller").parameters["alpha_l1"] == 0.5 and c1.component("plant").step == 0.0005


@pytest.mark.parametrize("law, message", [
    ([{"controller.step": 0.002}], "sweep.law[0].label: is required"),
    ([{"label": "a"}, {"label": "a"}], "sweep.law[1].label: 'a' names an earlier entry too"),
    ([{"label": "a"}, 0.5], "sweep.law: must hold values or tables"),
    ([{"label": "a", "name": "x"}], "sweep.law[0].name: must be a dotted key of the scenario that can be swept"),
])
def test_bad_bundle_axes_are_named(law, message):
    with pytest.raises(ScenarioError) as refused:
        validate(with_(sweep={"law": law}), "my.toml")
    assert any(message in p for p in refused.value.problems), refused.value.problems


def test_a_key_inside_a_bundle_cannot_be_set_too(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text((SCENARIOS / "paper_c1.toml").read_text()
                    + '\n[[sweep.law]]\nlabel = "slow"\n"controller.step" = 0.01\n')
    with pytest.raises(ScenarioError, match=r"--set controller.step: this key is swept"):
        load(path, ["controller.step=0.002"])


@pytest.mark.parametrize("key, near", [("controler", "controller"), ("mastr", "master")])
def test_a_table_without_fmu_near_a_component_or_a_schema_key_is_one_typo(key, near):
    """``--set controler.step=...`` or ``[mastr]``: one problem, naming the table and what it is near."""
    with pytest.raises(ScenarioError) as refused:
        validate(with_(**{f"{key}__step": 0.002}), "my.toml")
    assert refused.value.problems == [f"my.toml: {key}: unknown key (did you mean {near!r}?); a component table "
                                      f"needs an fmu key"]
