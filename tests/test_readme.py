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
