"""The README stays the front door: short, its set-up commands those of CI (the rest is in docs/, tests/test_docs.py)."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text().splitlines()
    test_command = readme[readme.index("# set up and run the tests") + 1]
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_the_readme_is_short_and_opens_with_the_set_up():
    readme = (ROOT / "README.md").read_text().splitlines()
    assert len(readme) <= 200
    assert readme[2] == "```sh" and readme[3].startswith("# set up and run the main job")
    quick_start = readme[readme.index("## Quick start"):]
    commands = [line for line in quick_start[:quick_start.index("```", quick_start.index("```sh") + 1)]
                if line and not line.startswith(("#", "```", "From the top"))]
    assert len(commands) <= 10
