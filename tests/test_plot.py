"""``flexcosim plot`` and ``--figure-format``: figures in png, svg and pdf, axes labelled with units, bad input."""
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator import cli

ROOT = Path(__file__).resolve().parents[1]
C1 = str(ROOT / "scenarios" / "paper_c1.toml")
MAGIC = {"png": (b"\x89PNG",), "svg": (b"<?xml", b"<svg"), "pdf": (b"%PDF",)}


def main(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def svg_text(path):
    """The texts of an SVG: its plain text elements (``svg.fonttype`` none writes text as text) and the
    sources of its mathtext, which matplotlib writes glyph by glyph after a comment of the source."""
    svg = path.read_text()
    return re.findall(r"<text[^>]*>([^<]+)", svg) + re.findall(r"<!-- (.*?) -->", svg)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, fmu_dir):
    """The folder of a 0.2 s run of paper_c1 (its own subprocess: the CLI end to end)."""
    out = tmp_path_factory.mktemp("run")
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", C1, "--set", "stop_time=0.2",
                           "--fmus", str(fmu_dir), "--out", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture
def run_copy(short_run, tmp_path):
    """A copy of the short run's result files, to change or to plot into."""
    for name in ("paper_c1.csv", "paper_c1.json", "paper_c1.units.json"):
        shutil.copy(short_run / name, tmp_path / name)
    return tmp_path


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_plot_writes_each_format_beside_the_csv(run_copy, capsys, fmt):
    args = ["--figure-format", fmt] if fmt != "png" else []
    code, out, err = main(capsys, "plot", run_copy / "paper_c1.csv", *args)
    assert code == 0, err
    figure = run_copy / f"paper_c1_plot.{fmt}"
    assert str(figure) in out and figure.read_bytes().startswith(MAGIC[fmt])


def test_plot_labels_each_unit_on_its_own_axis(run_copy, capsys):
    out = run_copy / "fig.svg"
    code, _, err = main(capsys, "plot", run_copy / "paper_c1.csv", "--out", out, "--figure-format", "svg")
    assert code == 0, err
    text = svg_text(out)
    assert {"angle [rad]", "current [A]", "time [s]"} <= set(text)  # the default: angles and commands
    assert "plant.q_l1" in text and "controller.i_m2" in text and "set point $q^*$" in text


def test_plot_of_chosen_signals_and_an_unknown_unit(run_copy, capsys):
    units = json.loads((run_copy / "paper_c1.units.json").read_text())
    del units["plant.H"]
    (run_copy / "paper_c1.units.json").write_text(json.dumps(units))
    out = run_copy / "fig.svg"
    code, _, err = main(capsys, "plot", run_copy / "paper_c1.csv", "--signals", "plant.dq_l1", "plant.tau_1",
                        "plant.H", "--out", out, "--figure-format", "svg")
    assert code == 0, err
    text = set(svg_text(out))
    assert {"angular rate [rad/s]", "torque [N.m]", "(unit unknown)"} <= text
    assert "angle [rad]" not in text


def test_plot_takes_the_units_of_the_json_without_the_sidecar(run_copy, capsys):
    (run_copy / "paper_c1.units.json").unlink()
    out = run_copy / "fig.svg"
    code, _, err = main(capsys, "plot", run_copy / "paper_c1.csv", "--out", out, "--figure-format", "svg")
    assert code == 0, err
    assert {"angle [rad]", "current [A]"} <= set(svg_text(out))


def test_plot_reads_a_parquet_result_as_its_csv(run_copy, capsys):
    from orchestrator.cosim import results

    results.write(results.read(run_copy / "paper_c1.csv"), run_copy, "parquet")  # beside it, the CSV removed
    assert not (run_copy / "paper_c1.csv").exists()
    out = run_copy / "fig.svg"
    code, _, err = main(capsys, "plot", run_copy / "paper_c1.parquet", "--out", out, "--figure-format", "svg")
    assert code == 0, err
    text = svg_text(out)
    assert {"angle [rad]", "current [A]", "time [s]"} <= set(text) and "plant.q_l1" in text


def test_plot_refuses_a_truncated_parquet(run_copy, capsys):
    from orchestrator.cosim import results

    path = results.write(results.read(run_copy / "paper_c1.csv"), run_copy, "parquet")
    path.write_bytes(path.read_bytes()[:100])
    err = _refused(capsys, run_copy, path)
    assert "paper_c1.parquet: not a flexcosim result (ArrowInvalid: " in err


def _refused(capsys, folder, *args):
    before = set(folder.rglob("*"))
    code, _, err = main(capsys, "plot", *args)
    assert code == 2 and "Traceback" not in err and err.startswith("flexcosim plot: error: ")
    assert set(folder.rglob("*")) == before  # nothing written
    return err


def test_plot_refuses_a_missing_file(tmp_path, capsys):
    err = _refused(capsys, tmp_path, tmp_path / "nope.csv")
    assert "nope.csv: no such file" in err


def test_plot_refuses_a_csv_that_is_no_flexcosim_result(tmp_path, capsys):
    (tmp_path / "other.csv").write_text("time,x\n0,1\n1,2\n")
    err = _refused(capsys, tmp_path, tmp_path / "other.csv")
    assert "not a flexcosim result" in err and "other.json is missing" in err


def test_plot_refuses_an_unknown_signal_with_the_close_matches(run_copy, capsys):
    err = _refused(capsys, run_copy, run_copy / "paper_c1.csv", "--signals", "plant.q_l1", "plant.q_l3")
    assert "unknown signal 'plant.q_l3'" in err and "close matches: " in err and "plant.q_l1" in err


def test_run_writes_its_figures_in_the_format_asked(tmp_path, fmu_dir, capsys):
    code, _, err = main(capsys, "run", C1, "--set", "stop_time=0.1", "--fmus", fmu_dir, "--out", tmp_path,
                        "--figure-format", "svg")
    assert code == 0, err
    names = {p.name for p in tmp_path.iterdir()}
    assert {"paper_c1_positions.svg", "paper_c1_control.svg"} <= names and not any(n.endswith(".png") for n in names)
    text = svg_text(tmp_path / "paper_c1_control.svg")
    assert "current [A]" in text and "time [s]" in text and any(t.startswith("saturation bound") for t in text)
    assert "angle [rad]" in svg_text(tmp_path / "paper_c1_positions.svg")


@pytest.mark.parametrize("scale", [1e-4, 3e-3, 1.0, 2e3, 1e4, 1e5, 3e6])
@pytest.mark.parametrize("draw", ["positions", "control"])
def test_a_runs_figure_keeps_every_label_inside_it(tmp_path, monkeypatch, scale, draw):
    """A run's figures take fixed margins (no tight_layout pass): no tick label, axis label, title or offset
    text may cross the figure's edge, from a small amplitude to a blow-up in a run that diverged."""
    import matplotlib.pyplot as plt
    import numpy as np
    import pandas as pd

    from orchestrator.cosim.results import Results
    from orchestrator.presentation import plots

    t = np.linspace(0.0, 20.0, 2001)
    columns = {c: -scale * np.sin(t + k) * (1 + t) for k, c in enumerate(plots.POSITIONS + plots.CONTROL)}
    res = Results("a_long_scenario_name", pd.DataFrame(dict(time=t, **columns)), diverged=scale > 1,
                  diverged_at=20.0 if scale > 1 else None)
    kept = []
    monkeypatch.setattr(plots.plt, "close", kept.append)
    if draw == "positions":
        plots.positions(res, tmp_path / "f.png", [0.3, -1.2])
    else:
        plots.control(res, tmp_path / "f.png", [1.2, 1.2])
    fig = kept[0]
    renderer = fig.canvas.get_renderer()
    box, edge = fig.get_tightbbox(renderer), fig.bbox_inches
    assert edge.x0 <= box.x0 and box.x1 <= edge.x1 and edge.y0 <= box.y0 and box.y1 <= edge.y1, (box, edge)
    plt.close(fig)
