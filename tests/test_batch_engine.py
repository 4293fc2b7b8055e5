"""The batch engine's parts and its place in the studies: random streams, refusals, the engine choice and its record,
the cross-check that ends a study with exit 5, ``run --engine batch``, and the compiled loop's cache."""
import json
import random
import shutil
import zipfile

import numpy as np
import pandas as pd
import pytest

from conftest import resolved_scenario, scenario
from helpers import ROOT
from orchestrator import cli
from orchestrator.batch import kernel, streams
from orchestrator.batch import runs as batch_runs
from orchestrator.cosim.scenario import load
from orchestrator.errors import FlexcosimError
from orchestrator.execution import agreement, engines
from orchestrator.storage import cache_dir

MC_C1 = ROOT / "scenarios" / "mc_c1.toml"


@pytest.mark.parametrize("seed", [0, 1, 7, 4096, 2**32 - 1, 2**32, 2**40 + 12345, 2**64 + 3])
def test_the_noise_stream_is_random_random_draw_by_draw(seed):
    """uniform() and gauss() in any order, past the 624 words of one twist, as the Encoder FMU draws them."""
    reference, mt, kept = random.Random(seed), np.zeros(streams.SIZE, dtype=np.uint64), np.zeros(1)
    streams.seeded(streams.seed_words(seed), mt)
    order = np.random.default_rng(seed % 1000).integers(0, 2, 1500)
    for draw in order:
        if draw:
            assert streams.gauss(mt, kept) == reference.gauss(0.0, 1.0)
        else:
            assert streams.uniform(mt) == reference.random()


def _two_encoders():
    raw = scenario(stop=0.1)
    raw["left"] = {"fmu": "Encoder", "step": 0.001}
    raw["right"] = {"fmu": "Encoder", "step": 0.001}
    raw["connections"] = [f"plant.{q} -> {e}.{q}_true" for e in ("left", "right") for q in ("q_l1", "q_l2")] + [
        "plant.q_m1 -> left.q_m1_true", "plant.q_m2 -> left.q_m2_true", "left -> controller", "controller -> plant"]
    return resolved_scenario(raw)


def _not_our_build(fmu_paths, tmp_path):
    """The plant FMU with one of its bundled sources changed: built by someone, but not from these sources."""
    changed = tmp_path / "FlexJointPlant.fmu"
    with zipfile.ZipFile(fmu_paths["FlexJointPlant"]) as src, zipfile.ZipFile(changed, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename.endswith("flexjoint.py"):
                data += b"\n# edited\n"
            dst.writestr(item, data)
    raw = scenario(stop=0.1)
    raw["plant"]["fmu"] = str(changed)
    return resolved_scenario(raw, str(tmp_path / "s.toml")), changed


def test_what_the_batch_engine_does_not_run_is_refused_before_anything_runs(fmu_paths, tmp_path):
    two = _two_encoders()
    with pytest.raises(FlexcosimError, match=r"--engine batch: the components 'left', 'right' are all of the kind "
                                             r"sensor: the batch engine runs at most one; run it with --engine fmu"):
        engines.choose([two], "batch")
    auto = engines.choose([two], "auto")
    assert auto.name == "fmu" and auto.why.startswith("the batch engine does not run it: the components 'left'")
    foreign, path = _not_our_build(fmu_paths, tmp_path)
    with pytest.raises(FlexcosimError, match=rf"component 'plant' is the FMU file {path}, which is not a build of "
                                             r"the installed flexcosim sources"):
        engines.choose([foreign], "batch")
    with pytest.raises(FlexcosimError, match="not a build of the installed flexcosim sources"):
        batch_runs.simulate_one(foreign)
    assert engines.choose([two], "fmu").why == "asked for (--engine fmu)"
    with pytest.raises(FlexcosimError, match=r"engine 'numpy': expected one of auto, batch, fmu"):
        engines.choose([two], "numpy")


def test_a_copy_of_our_own_build_runs_on_the_batch_engine(fmu_paths, tmp_path):
    """What decides is the file's bytes, not where it lies."""
    copy = tmp_path / "elsewhere" / "plant.fmu"
    copy.parent.mkdir()
    shutil.copy(fmu_paths["FlexJointPlant"], copy)
    raw = scenario(stop=0.1)
    raw["plant"]["fmu"] = str(copy)
    copied, named = resolved_scenario(raw), resolved_scenario(scenario(stop=0.1))
    assert engines.choose([copied], "auto").name == "batch"
    pd.testing.assert_frame_equal(batch_runs.simulate_one(copied).table, batch_runs.simulate_one(named).table)


def test_chosen_spreads_the_checked_runs_and_takes_the_first_and_last():
    assert agreement.chosen(range(10), 3) == [0, 4, 9] and agreement.chosen(range(10), 1) == [0]
    assert agreement.chosen(range(2), 3) == [0, 1] and agreement.chosen(range(5), 0) == []


def _montecarlo(out, fmu_dir, *extra):
    return cli.main(["montecarlo", str(MC_C1), "--samples", "6", "--seed", "3", "--set", "stop_time=0.2", "--out",
                     str(out), "--fmus", str(fmu_dir), "--jobs", "1", *extra])


def test_a_study_on_the_batch_engine_records_its_cross_check(tmp_path, fmu_dir, capsys):
    assert _montecarlo(tmp_path / "out", fmu_dir, "--crosscheck", "2") == 0
    record = json.loads((tmp_path / "out" / "montecarlo.json").read_text())["engine"]
    assert record["name"] == "batch" and record["why"].startswith("every run is of flexcosim's own models")
    check = record["crosscheck"]
    assert [c["name"] for c in check["runs"]] == ["mc_c1-00000", "mc_c1-00005"]
    assert check["agree"] and check["largest_difference_rad"] <= agreement.TOLERANCE
    assert "on the batch engine" in capsys.readouterr().out
    assert _montecarlo(tmp_path / "fmu", fmu_dir, "--engine", "fmu") == 0
    fmu = json.loads((tmp_path / "fmu" / "montecarlo.json").read_text())["engine"]
    assert fmu == dict(name="fmu", why="asked for (--engine fmu)")
    batch_table, fmu_table = (pd.read_csv(tmp_path / f / "montecarlo.csv") for f in ("out", "fmu"))
    pd.testing.assert_frame_equal(batch_table, fmu_table)


@pytest.mark.parametrize("count", ["-1", "two"])
def test_a_bad_crosscheck_count_is_bad_input(tmp_path, fmu_dir, capsys, count):
    try:
        code = _montecarlo(tmp_path / "out", fmu_dir, "--crosscheck", count)
    except SystemExit as parsed:  # argparse refuses what is not an int
        code = parsed.code
    assert code == 2
    assert not (tmp_path / "out").exists()
    err = capsys.readouterr().err
    assert "--crosscheck" in err and "Traceback" not in err


def test_engines_that_disagree_end_the_study_with_exit_5_naming_the_runs(tmp_path, fmu_dir, capsys, monkeypatch):
    """A tolerance below 0 makes any run disagree: what a real disagreement would do, without one."""
    monkeypatch.setattr(agreement, "TOLERANCE", -1.0)
    assert _montecarlo(tmp_path / "out", fmu_dir) == 5
    err = capsys.readouterr().err
    assert "mc_c1: the batch engine and the FMU co-simulation disagree beyond -1 rad on 3 of 3 runs checked " \
           "(mc_c1-00000: largest difference 0 rad, batch 'completed', FMU 'completed'; mc_c1-00002" in err
    stats = json.loads((tmp_path / "out" / "montecarlo.json").read_text())
    assert not stats["engine"]["crosscheck"]["agree"]
    assert len(pd.read_csv(tmp_path / "out" / "montecarlo.csv")) == 6  # the study's data are kept


def test_run_on_the_batch_engine_writes_the_fmu_runs_files(tmp_path, fmu_dir):
    for engine in ("fmu", "batch"):
        assert cli.main(["run", str(ROOT / "scenarios" / "hw_c1.toml"), "--set", "stop_time=0.3", "--out",
                         str(tmp_path / engine), "--fmus", str(fmu_dir), "--engine", engine]) == 0
    assert (tmp_path / "batch" / "hw_c1.csv").read_bytes() == (tmp_path / "fmu" / "hw_c1.csv").read_bytes()
    meta = {e: json.loads((tmp_path / e / "hw_c1.json").read_text()) for e in ("fmu", "batch")}
    assert meta["batch"]["metrics"] == meta["fmu"]["metrics"] and meta["batch"]["status"] == "completed"


def test_the_compiled_loop_is_cached_under_the_digest_of_its_sources(tmp_path, monkeypatch):
    batch_runs.simulate_one(resolved_scenario(scenario(stop=0.01)))
    assert list((cache_dir() / "batch" / kernel.sources_digest()).rglob("*.nbi"))  # a new process loads it
    source = tmp_path / "equations.py"
    source.write_text("x = 1\n")
    fake = type("Module", (), {"__file__": str(source)})
    monkeypatch.setattr(kernel, "MODULES", (fake,))
    before = kernel.sources_digest()
    source.write_text("x = 2\n")
    assert kernel.sources_digest() != before


def test_runs_of_other_schedules_are_not_one_batch():
    c1 = resolved_scenario(scenario(stop=0.05))
    other = load(ROOT / "scenarios" / "paper_c1.toml", ["stop_time=0.05", "controller.step=0.002"])
    with pytest.raises(ValueError, match="its schedule differs from the batch's first run's"):
        batch_runs.simulate([c1, resolved_scenario(other.raw)])
