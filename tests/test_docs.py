"""The documentation stays true: every example of README.md and docs/ runs, and what the pages generate is the code's.

The conventions are those of docs/README.md ("The examples are tested"): the fenced ``sh``,
``console`` and ``python`` blocks of each page run in order, in a scratch folder laid out as the top
of a checkout whose build/fmus holds the test session's FMUs; a ``text`` block after
``<!-- docs-test: output -->`` is the output of the block before it; a block with another
``<!-- docs-test: ... -->`` comment is not run, and names the test that runs it in a reduced form.
"""
import contextlib
import importlib
import io
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from orchestrator import registry
from orchestrator.cli import make_parser
from orchestrator.fmu import catalog

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
RUN = ("sh", "console", "python")
MAX_NOT_RUN = 5  # the blocks too slow for the suite, or that need a cluster: keep them few
FENCE = re.compile(r"^( *)```(\w*)\s*$")
MARKER = re.compile(r"^\s*<!-- docs-test: (.*?) -->\s*$")
NAMED_TEST = re.compile(r"tests/(\w+\.py)::(\w+)")
OUTPUT = "output"
RESULT_FILE = re.compile(r"(?<![\w./-])([\w./-]+\.(?:csv|json|png|svg|pdf|parquet|fmu|ssp|xml))\b")


@dataclass
class Block:
    """One fenced block of a page."""

    page: Path
    line: int  # of the opening fence, from 1
    language: str
    code: str
    marker: str = ""  # its docs-test comment, before or just after it
    output: "Block | None" = None  # the text block marked as its output

    def __str__(self):
        return f"{self.page.relative_to(ROOT)}:{self.line} ({self.language})"


def blocks(page):
    """The fenced blocks of a page, in order, each with its marker and its output block."""
    lines = page.read_text().splitlines()
    found, i = [], 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        indent, language = match.groups()
        end = i + 1
        while end < len(lines) and lines[end].rstrip() != f"{indent}```":
            end += 1
        assert end < len(lines), f"{page.name}:{i + 1}: a fence that is never closed"
        code = "".join(line[len(indent):] + "\n" if line.startswith(indent) else line.lstrip() + "\n"
                       for line in lines[i + 1:end])
        block = Block(page, i + 1, language, code)
        before = MARKER.match(lines[i - 1]) if i else None
        after = MARKER.match(lines[end + 1]) if end + 1 < len(lines) else None
        if after and (after.group(1) == OUTPUT or (end + 2 < len(lines) and FENCE.match(lines[end + 2]))):
            after = None  # it is the next block's
        if before and before.group(1) == OUTPUT:
            runs = [b for b in found if b.language in ("sh", "python")]
            assert language == "text" and runs, f"{block}: an output block follows no sh or python block"
            assert runs[-1].output is None, f"{block}: a second output block for {runs[-1]}"
            runs[-1].output = block
        else:
            block.marker = (before or after).group(1) if (before or after) else ""
        found.append(block)
        i = end + 1
    return found


def prose(page):
    """A page's text outside its fenced blocks."""
    kept, inside = [], False
    for line in page.read_text().splitlines():
        if FENCE.match(line):
            inside = not inside
            continue
        if not inside:
            kept.append(line)
    return "\n".join(kept)


# --- how the blocks run


def shown_lines_missing(shown, actual):
    """The first shown line that is not in ``actual`` after the ones before it, or None.

    ``...`` in a line stands for any text, and a line of only ``...`` for lines left out.
    """
    lines = [line.rstrip() for line in re.split(r"[\r\n]+", actual)]
    at = 0
    for want in shown:
        if want.strip() == "...":
            continue
        pattern = re.compile(".*?".join(re.escape(part) for part in want.rstrip().split("...")))
        while at < len(lines) and not pattern.fullmatch(lines[at]):
            at += 1
        if at == len(lines):
            return want
        at += 1
    return None


def console_commands(code):
    """``[(command, shown output lines), ...]`` of a console block; a command may go on after a trailing ``\\``."""
    commands = []
    lines = code.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("$ "):
            command = line[2:]
            while command.endswith("\\") and i + 1 < len(lines):
                i += 1
                command += "\n" + lines[i]
            commands.append((command, []))
        else:
            assert commands, f"output before any command: {line!r}"
            commands[-1][1].append(line)
        i += 1
    return commands


def checkout_like(folder, fmu_dir):
    """A folder laid out as the top of a checkout: its scenarios, examples, benchmarks; the session's FMUs."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "pyproject.toml", folder)  # so that flexcosim takes it for a checkout: FMUs in build/fmus
    shutil.copytree(ROOT / "scenarios", folder / "scenarios")
    for name in ("examples", "benchmarks"):
        (folder / name).symlink_to(ROOT / name, target_is_directory=True)
    fmus = folder / "build" / "fmus"
    fmus.mkdir(parents=True)
    for fmu in Path(fmu_dir).glob("*.fmu"):  # a rebuild would replace the link, never the session's file
        (fmus / fmu.name).symlink_to(fmu)
    return folder


def bash(script, folder, env):
    done = subprocess.run(["bash", "-c", script], cwd=folder, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=300)
    return done.returncode, done.stdout


def check_result_files(block, output, folder):
    """Every result file the output names exists and is not empty."""
    for name in RESULT_FILE.findall(output):
        path = Path(name) if Path(name).is_absolute() else folder / name
        assert path.is_file() and path.stat().st_size > 0, f"{block}: it names {name}, which is not there"


def check_output(block, shown, output):
    missing = shown_lines_missing(shown, output)
    assert missing is None, f"{block}: this line of its output is not printed: {missing!r}\nprinted:\n{output}"


def run_sh(block, folder, env):
    code, output = bash("set -euo pipefail\n" + block.code, folder, env)
    assert code == 0, f"{block} exited with {code}:\n{output}"
    assert output.strip(), f"{block} printed nothing"
    check_result_files(block, output, folder)
    if block.output:
        check_output(block, block.output.code.splitlines(), output)


def run_console(block, folder, env):
    commands = console_commands(block.code)
    script = ["set -o pipefail"]
    for k, (command, _) in enumerate(commands):
        script += [f"echo '@@docs-command {k}@@'", command, f"echo \"@@docs-status {k} $?@@\""]
    _, output = bash("\n".join(script) + "\n", folder, env)
    for k, (command, shown) in enumerate(commands):
        part = output.split(f"@@docs-command {k}@@\n", 1)[1].split(f"@@docs-status {k} ", 1)
        assert len(part) == 2, f"{block}: $ {command} did not finish:\n{output}"
        printed, status = part[0], part[1].split("@@", 1)[0]
        assert status == "0", f"{block}: $ {command} exited with {status}:\n{printed}"
        check_result_files(block, printed, folder)
        check_output(block, shown, printed)


def run_python(block, folder, monkeypatch):
    monkeypatch.chdir(folder)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(block.code, str(block), "exec"), {"__name__": "__docs__"})
    if block.output:
        check_output(block, block.output.code.splitlines(), printed.getvalue())


def shell_commands(block):
    """The argument lists of a shell block's commands (split at ``&&``, ``||``, ``;`` and ``|``)."""
    if block.language == "console":
        lines = [command.replace("\\\n", " ") for command, _ in console_commands(block.code)]
    else:
        lines = block.code.replace("\\\n", " ").splitlines()
    commands = []
    for line in lines:
        lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        current = []
        for token in lexer:
            if set(token) <= set(";&|"):
                commands.append(current)
                current = []
            else:
                current.append(token)
        commands.append(current)
    return [c for c in commands if c]


def check_not_run(block):
    """A block the suite does not run: its named tests exist, its flexcosim commands parse, its Python compiles."""
    named = NAMED_TEST.findall(block.marker)
    assert named, f"{block}: its comment {block.marker!r} names no test (tests/<file>.py::<test>)"
    for file, test in named:
        source = ROOT / "tests" / file
        assert source.is_file() and re.search(rf"^def {test}\(", source.read_text(), re.M), \
            f"{block}: no test {file}::{test}"
    if block.language == "python":
        compile(block.code, str(block), "exec")
        return
    parser = make_parser()
    for argv in shell_commands(block):
        if argv[0] == "flexcosim":
            try:
                parser.parse_args(argv[1:])
            except SystemExit:
                pytest.fail(f"{block}: {shlex.join(argv)} does not parse")
        elif argv[0] in ("python", "python3") and argv[1:2] == ["-c"]:
            compile(argv[2], str(block), "exec")


@pytest.mark.parametrize("page", [str(p.relative_to(ROOT)) for p in PAGES])
def test_every_example_of_the_page_runs(page, tmp_path, fmu_dir, monkeypatch):
    folder = None
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               MPLBACKEND="Agg", FLEXCOSIM_CACHE=str(tmp_path / "cache"))
    for block in blocks(ROOT / page):
        if block.language not in RUN:
            continue
        if block.marker:
            check_not_run(block)
            continue
        folder = folder or checkout_like(tmp_path / "checkout", fmu_dir)
        if block.language == "sh":
            run_sh(block, folder, env)
        elif block.language == "console":
            run_console(block, folder, env)
        else:
            run_python(block, folder, monkeypatch)


def test_the_examples_not_run_are_few_and_say_why():
    not_run = [b for page in PAGES for b in blocks(page) if b.language in RUN and b.marker]
    assert len(not_run) <= MAX_NOT_RUN, "\n".join(map(str, not_run))
    for block in not_run:
        assert NAMED_TEST.search(block.marker), block
    assert all(b.language in RUN for page in PAGES for b in blocks(page) if b.marker), "a comment on a block never run"


def test_the_shown_output_is_matched_line_by_line():
    assert shown_lines_missing(["a ...", "...", "c"], "a b\nx\nc\n") is None
    assert shown_lines_missing(["c", "a ..."], "a b\nc\n") == "a ..."
    assert shown_lines_missing(["a"], "ab\n") == "a"


# --- what the pages generate or quote from the code


def test_the_models_page_documents_every_fmu_variable(fmu_paths):
    page = (DOCS / "models.md").read_text()
    begin, end = "<!-- fmu-variables:begin -->\n", "<!-- fmu-variables:end -->"
    section = page[page.index(begin) + len(begin):page.index(end)]
    assert section == catalog.markdown(fmu_paths)


def test_the_api_example_prints_the_euler_limit_of_x_cm():
    """The API example's printed limit is x_cm1's own explicit Euler limit, 2 / (R_cm (alpha_m beta_m + K_c))."""
    from fmus.controller.sat_pbc import Parameters

    page = DOCS / "python-api.md"
    text = page.read_text()
    assert "<!-- api-example:begin -->\n```python\n" in text and "```\n<!-- api-example:end -->" in text
    example = next(b for b in blocks(page) if b.language == "python")
    assert example.output is not None and not example.marker
    P = Parameters()  # paper_c1's gains
    shown = example.output.code.splitlines()
    assert shown[1] == f"max stable step: {2e3 / (P.R_cm1 * (P.alpha_m1 * P.beta_m1 + P.K_c1)):.1f} ms"


def _parameter_checks():
    page = (DOCS / "scenarios.md").read_text()
    begin, end = "<!-- parameter-checks:begin -->\n", "<!-- parameter-checks:end -->"
    rows = page[page.index(begin) + len(begin):page.index(end)].strip().splitlines()[2:]
    for row in rows:
        model, names, check = (cell.strip() for cell in row.strip("|").split("|"))
        yield model, names.strip("`").split(), check


#: A check of the table -> (values it accepts, besides each parameter's default; values it refuses).
_BOUNDS = {
    "finite and > 0": ((), (0.0, -1.0, math.inf, math.nan)),
    "finite and >= 0": ((0.0,), (-1e-3, math.inf, math.nan)),
    "finite": ((), (math.inf, -math.inf, math.nan)),
    "> 0 (`inf` lifts the limit)": ((math.inf,), (0.0, -1.0, math.nan)),
    "a whole number >= 0": ((0.0, 7.0), (1.5, -1.0, math.inf, math.nan)),
}


def test_the_parameter_checks_are_the_models():
    from fmus.parameters import ParameterError

    listed = set()
    for model, names, check in _parameter_checks():
        classes = registry.MODELS[model].parameter_classes
        for name in names:
            assert (model, name) not in listed, f"{model}.{name} is listed twice"
            listed.add((model, name))
            cls = next(c for c in classes if name in c.__dataclass_fields__)
            default = cls.__dataclass_fields__[name].default
            if check in _BOUNDS:
                accepted, refused = _BOUNDS[check]
            else:  # a choice: '"a"', '"b"' or '"c"'
                accepted, refused = tuple(re.findall(r'"(\w+)"', check)), ("no such choice",)
                assert accepted, f"unknown check {check!r}"
            for value in (default, *accepted):
                cls(**{name: value})
            for value in refused:
                with pytest.raises(ParameterError):
                    cls(**{name: value})
    every = {(m.name, f) for m in registry.MODELS.values() for c in m.parameter_classes for f in c.__dataclass_fields__}
    assert listed == every, f"not listed: {sorted(every - listed)}; not parameters: {sorted(listed - every)}"


# --- links and names


def _anchors(page):
    """GitHub's anchors of a page's headings."""
    seen, anchors = {}, set()
    for line in prose(page).splitlines():
        if re.match(r"#{1,6} ", line):
            slug = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
            anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
            seen[slug] = seen.get(slug, 0) + 1
    return anchors


def test_every_link_between_the_pages_leads_somewhere():
    for page in PAGES:
        text = prose(page)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"\w+:", target):
                continue
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            assert file.exists(), f"{page.name}: link to {target}: no such file"
            if anchor:
                assert anchor in _anchors(file), f"{page.name}: link to {target}: no such heading"
        stale = re.findall(r'see "[A-Z][^"]*"|"[A-Z][^"]*" (?:below|above)', text)
        assert not stale, f"{page.name}: sections named instead of linked: {stale}"


def test_every_page_is_listed_by_the_readme_and_the_index():
    readme, index = (ROOT / "README.md").read_text(), (DOCS / "README.md").read_text()
    for page in DOCS.glob("*.md"):
        if page.name != "README.md":
            assert f"](docs/{page.name})" in readme and f"]({page.name})" in index, page.name
            assert page.read_text().startswith("# "), f"{page.name}: opens with its title"


def _resolves(dotted):
    """Whether ``a.b.c`` is a module, or an attribute of one."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attribute in parts[k:]:
            if not hasattr(obj, attribute):
                return False
            obj = getattr(obj, attribute)
        return True
    return False


def test_every_file_and_module_the_pages_name_exists():
    """Outside the module map (rewritten by hand), a path or a module named in backquotes is there."""
    for page in PAGES:
        text = prose(page)
        if "<!-- module-map -->" in text:
            text = text.split("<!-- module-map -->")[0] + text.split("<!-- module-map:end -->")[1]
        for path in re.findall(r"`((?:orchestrator|fmus|tests|examples|benchmarks|scenarios)/[^`\s:]*)", text):
            if "<" not in path and "*" not in path:
                assert (ROOT / path).exists(), f"{page.name}: {path} does not exist"
        for dotted in re.findall(r"`((?:orchestrator|fmus)(?:\.\w+)+)", text):
            assert _resolves(dotted), f"{page.name}: {dotted} does not exist"
