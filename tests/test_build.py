"""flexcosim build: incremental rebuilds, clear failures, wheel installs, and FMU isolation."""
import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmus.controller import sat_pbc
from orchestrator.registry import MODELS
from orchestrator.fmu import binary
from orchestrator.fmu.build import build_all
from orchestrator.fmu.bundle import BuildError, built_digest, default_sources, source_digest
from orchestrator.cosim.instance import FmuInstance

ROOT = Path(__file__).resolve().parents[1]


def copy_sources(tmp_path):
    target = tmp_path / "fmus"
    shutil.copytree(default_sources(), target, ignore=shutil.ignore_patterns("__pycache__"))
    return target


def test_rebuilds_only_the_fmus_whose_sources_changed(tmp_path):
    sources = copy_sources(tmp_path)
    out = tmp_path / "out"
    log = []
    build_all(out, source_dir=sources, log=log.append)
    assert all("built" in line for line in log) and len(log) == len(MODELS)
    first = {m: built_digest(out / f"{m}.fmu") for m in MODELS}
    log.clear()
    build_all(out, source_dir=sources, log=log.append)
    assert all("up to date" in line for line in log)
    law = sources / "controller" / "sat_int_pbc.py"
    law.write_text(law.read_text() + "\n# a comment changes the digest\n")
    log.clear()
    build_all(out, source_dir=sources, log=log.append)
    rebuilt = {line.split()[0] for line in log if " built " in line}
    assert rebuilt == {"SatIntPbc"}
    assert built_digest(out / "SatIntPbc.fmu") != first["SatIntPbc"]


def test_source_digest_is_the_digest_the_build_gives(fmu_paths):
    assert {m: source_digest(m) for m in MODELS} == {m: built_digest(p) for m, p in fmu_paths.items()}
    assert len(set(source_digest(m) for m in MODELS)) == len(MODELS)


def test_missing_sources_give_a_clear_error(tmp_path):
    with pytest.raises(BuildError, match="no __init__.py"):
        build_all(tmp_path / "out", source_dir=tmp_path)
    sources = copy_sources(tmp_path)
    (sources / "controller" / "satpbc_fmu.py").unlink()
    with pytest.raises(BuildError, match="missing controller.satpbc_fmu"):
        build_all(tmp_path / "out", source_dir=sources)


def test_cli_build_reports_errors_without_traceback(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--out", str(blocked / "x")],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert "flexcosim build: error:" in done.stderr and "Traceback" not in done.stderr


def test_fmu_code_is_stdlib_only():
    allowed = set(sys.stdlib_module_names) | {"pythonfmu", "pythonfmu3"}
    for path in default_sources().rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                assert name.split(".")[0] in allowed, f"{path}: imports {name}"


def test_each_fmu_runs_its_own_code_in_a_shared_interpreter(tmp_path, fmu_paths):
    """A SatPbc built from modified sources and the original one, loaded in one process."""
    sources = copy_sources(tmp_path)
    saturation = sources / "controller" / "saturation.py"
    text = saturation.read_text()
    assert "return alpha * math.tanh(beta * z)" in text
    saturation.write_text(text.replace("return alpha * math.tanh(beta * z)", "return 0.5 * alpha * math.tanh(beta * z)"))
    modified = build_all(tmp_path / "out", source_dir=sources)["SatPbc"]
    y = [0.3, -0.2, 0.1, 0.4]
    expected = sat_pbc.control(sat_pbc.Parameters(), [0.0] * 4, y)
    with FmuInstance(modified, "modified") as mod, FmuInstance(fmu_paths["SatPbc"], "original") as orig, \
            FmuInstance(modified, "modified_again") as mod2:
        for inst in (mod, orig, mod2):
            inst.initialize()
            inst.set(list(sat_pbc.INPUTS), y)
        assert orig.get(["i_m1", "i_m2"]) == pytest.approx(expected, rel=1e-15)
        assert mod.get(["i_m1", "i_m2"]) == pytest.approx([0.5 * e for e in expected], rel=1e-15)
        assert mod2.get(["i_m1", "i_m2"]) == mod.get(["i_m1", "i_m2"])


def linux_binaries(fmu, fmi=2):
    """The FMU's Linux binaries: file name -> bytes."""
    folder = f"binaries/{binary.PLATFORMS[fmi]}/"
    with zipfile.ZipFile(fmu) as z:
        return {n[len(folder):]: z.read(n) for n in z.namelist() if n.startswith(folder)}


def test_the_fmus_binary_is_the_loader_in_front_of_pythonfmus(fmu_paths):
    import pythonfmu

    runtime = (Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so")
    for model, path in fmu_paths.items():
        files = linux_binaries(path)
        assert set(files) == {f"{model}.so", f"{model}_pythonfmu.so"}
        assert files[f"{model}_pythonfmu.so"] == runtime.read_bytes()
        assert b"fmi2Instantiate" in files[f"{model}.so"] and files[f"{model}.so"] != runtime.read_bytes()
        assert binary.has_loader(path, 2)
        with zipfile.ZipFile(path) as z:
            assert z.getinfo(f"binaries/linux64/{model}.so").external_attr >> 16 == 0o100755


def test_without_a_c_compiler_the_fmus_keep_pythonfmus_binary_and_the_build_says_so(tmp_path, monkeypatch):
    """No cc or gcc on PATH: the runtime's binary as it is, a note in the log, and an FMU that still runs in
    a Python host; once a compiler is back, the next build puts the loader in."""
    sources = copy_sources(tmp_path)
    empty = tmp_path / "no-compiler"
    empty.mkdir()
    path = os.environ["PATH"]
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CC", raising=False)
    assert binary.find_compiler() is None
    log = []
    paths = build_all(tmp_path / "out", source_dir=sources, log=log.append)
    assert log[-1].startswith("note: no C compiler (cc or gcc) on PATH: FlexJointPlant, ")
    assert "keep pythonfmu's own Linux binary" in log[-1] and "LD_PRELOAD" in log[-1]
    assert len(log) == len(MODELS) + 1
    import pythonfmu

    runtime = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    assert linux_binaries(paths["SatPbc"]) == {"SatPbc.so": runtime.read_bytes()}
    with FmuInstance(paths["SatPbc"], "python-host") as inst:  # a Python host needs no loader
        inst.initialize()
        inst.step(0.0, 0.01)
    log.clear()
    build_all(tmp_path / "out", source_dir=sources, log=log.append)
    assert all(" up to date " in line for line in log[:-1]) and log[-1].startswith("note: no C compiler")
    monkeypatch.setenv("PATH", path)
    if binary.find_compiler() is None:
        pytest.skip("no C compiler here either")
    log.clear()
    build_all(tmp_path / "out", source_dir=sources, log=log.append)
    assert all(" built " in line for line in log) and len(log) == len(MODELS)
    assert all(binary.has_loader(p, 2) for p in paths.values())


def test_the_digest_covers_the_loader_sources(tmp_path, monkeypatch):
    loader = tmp_path / "loader"
    shutil.copytree(binary.LOADER_DIR, loader)
    monkeypatch.setattr(binary, "LOADER_DIR", loader)
    before = {fmi: source_digest("SatPbc", fmi) for fmi in (2, 3)}
    (loader / "fmi2_loader.c").write_text((loader / "fmi2_loader.c").read_text() + "\n/* changed */\n")
    assert source_digest("SatPbc", 2) != before[2] and source_digest("SatPbc", 3) == before[3]
    (loader / "loader_common.h").write_text((loader / "loader_common.h").read_text() + "\n/* changed */\n")
    assert source_digest("SatPbc", 3) != before[3]


def test_build_works_from_an_installed_wheel(tmp_path):
    """The wheel carries the FMU sources and the loader's: unpack it, and build with nothing else on the path."""
    wheel_dir = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheel_dir), str(ROOT)],
                   check=True, capture_output=True)
    (wheel,) = wheel_dir.glob("flexcosim-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    assert {p.name for p in (site / "orchestrator" / "fmu" / "loader").iterdir()} == {
        "loader_common.h", "fmi2_loader.c", "fmi3_loader.c"}
    out = tmp_path / "out"
    code = ("import sys; sys.path[:0] = [sys.argv[1]]; import orchestrator.fmu.build as b; "
            "assert b.default_sources().is_relative_to(sys.argv[1]); "
            "assert b.binary.LOADER_DIR.is_relative_to(sys.argv[1]); b.build_all(sys.argv[2], log=print)")
    done = subprocess.run([sys.executable, "-c", code, str(site), str(out)], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.glob("*.fmu")) == sorted(f"{m}.fmu" for m in MODELS)
    if binary.find_compiler() is not None:
        assert "note:" not in done.stdout and all(binary.has_loader(p, 2) for p in out.glob("*.fmu"))
