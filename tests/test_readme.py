"""The README stays true: its variable tables are those of the built FMUs, its commands those of CI."""
from pathlib import Path

from orchestrator.fmu import catalog

ROOT = Path(__file__).resolve().parents[1]


def test_readme_documents_every_fmu_variable(fmu_paths):
    readme = (ROOT / "README.md").read_text()
    begin, end = "<!-- fmu-variables:begin -->\n", "<!-- fmu-variables:end -->"
    section = readme[readme.index(begin) + len(begin):readme.index(end)]
    assert section == catalog.markdown(fmu_paths)


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text().splitlines()
    test_command = readme[readme.index("# set up and run the tests") + 1]
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_readme_api_example_runs(fmu_dir, monkeypatch, capsys):
    """The Python API example of the README, executed as it stands (FMUs from the test session's build)."""
    import orchestrator.api

    readme = (ROOT / "README.md").read_text()
    begin, end = "<!-- api-example:begin -->\n```python\n", "```\n<!-- api-example:end -->"
    code = readme[readme.index(begin) + len(begin):readme.index(end)]
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(orchestrator.api, "_fmu_dir", lambda given: fmu_dir if given is None else given)
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("completed q_l2(2 s) = ") and printed[0].endswith(" rad")
    from fmus.controller.sat_pbc import Parameters

    P = Parameters()  # paper_c1's gains: x_cm's explicit Euler update is stable up to 2 / (R_cm (alpha_m beta_m + K_c))
    assert printed[1] == f"max stable step: {2e3 / (P.R_cm1 * (P.alpha_m1 * P.beta_m1 + P.K_c1)):.1f} ms"
