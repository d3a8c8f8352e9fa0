"""generated/ up to date on any machine: the MANIFEST check, the comparison by skeleton and
numbers, determinism across hash seeds, BLAS threads and few-ulp perturbations."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cabledamp.cli import main
from cabledamp.codegen import compare
from cabledamp.codegen.generate import check, generate
from cabledamp.codegen.manifest import SOURCE_MODULES, check_folder, folder_inputs, read_manifest
from cabledamp.codegen.sources import Options
from cabledamp.derivation.parameters import load_params, to_toml

ROOT = Path(__file__).resolve().parents[1]
CHECKED_IN = ROOT / "generated"


# a generation in a fresh process that records the cabledamp modules it imported
_GENERATE = (
    "import json, sys\n"
    "from cabledamp.cli import main\n"
    "code = main(['generate', '--out', sys.argv[1]])\n"
    "mods = sorted(m for m in sys.modules if m.startswith('cabledamp'))\n"
    "open(sys.argv[2], 'w').write(json.dumps(mods))\n"
    "sys.exit(code)\n"
)
SUBPROCESS_ENVS = {
    "seed1": {"PYTHONHASHSEED": "1"},
    "seed4242": {"PYTHONHASHSEED": "4242"},
    "blas1": {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
    "blas2": {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"},
}


@pytest.fixture(scope="module")
def in_subprocesses(tmp_path_factory) -> dict[str, Path]:
    """The bundled defaults generated in fresh processes at the same time, by environment."""
    root = tmp_path_factory.mktemp("procs")
    outs, running = {}, []
    for name, extra in SUBPROCESS_ENVS.items():
        outs[name] = root / name
        cmd = [sys.executable, "-c", _GENERATE, str(outs[name]), str(root / f"{name}.json")]
        env = {**os.environ, **extra}
        running.append(
            subprocess.Popen(
                cmd, env=env, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
            )
        )
    for proc in running:
        output, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, output.decode()
    return outs


def _numbers_of(text: str) -> list[str]:
    return compare.split_numbers(text)[1]


# --- always up to date -------------------------------------------------------------------
def test_checked_in_folder_is_equivalent_to_a_fresh_generation(fresh):
    names = sorted(p.name for p in fresh.iterdir())
    assert {"plant.c", "plant.h", "controller.c", "controller.h", "MANIFEST"} <= set(names)
    result = compare.compare_folders(CHECKED_IN, fresh, labels=("generated/", "fresh"))
    assert result.equivalent, f"generated/ is stale; run `cabledamp generate`\n{result.report()}"
    assert result.numbers > 5000


def test_checked_in_folder_passes_the_check():
    _, substeps = folder_inputs(CHECKED_IN)
    result = check_folder(CHECKED_IN, Options(substeps=substeps or 2))
    assert result.differing == [], (result.differing, result.inputs_differ)


@pytest.mark.slow
def test_deterministic_across_hash_seeds(in_subprocesses):
    one, other = in_subprocesses["seed1"], in_subprocesses["seed4242"]
    names = sorted(p.name for p in one.iterdir())
    assert names == sorted(p.name for p in other.iterdir()) and "MANIFEST" in names
    for name in names:
        assert (one / name).read_bytes() == (other / name).read_bytes(), name


@pytest.mark.slow
def test_equivalent_across_blas_thread_counts(in_subprocesses):
    one, two = in_subprocesses["blas1"], in_subprocesses["blas2"]
    for a, b in ((one, two), (in_subprocesses["seed1"], one)):
        result = compare.compare_folders(a, b)
        assert result.equivalent, result.report()
        assert result.used < 0.5, result.report()


@pytest.mark.slow
def test_the_input_hash_covers_every_module_a_generation_imports(in_subprocesses):
    imported = json.loads((in_subprocesses["seed1"].parent / "seed1.json").read_text())
    listed = {
        package if name == "__init__.py" else f"{package}.{name[:-3]}"
        for package, names in SOURCE_MODULES
        for name in names
    }
    # the command line and the templates (hashed as templates) do not determine the code
    outside = {m for m in imported if m.startswith(("cabledamp.commands", "cabledamp.cli"))}
    missing = set(imported) - listed - outside - {"cabledamp.templates"}
    assert not missing, f"add to manifest.SOURCE_MODULES: {sorted(missing)}"


# the parameters that enter the design's matrix computations (LAPACK and BLAS, which round
# differently on other CPUs) and not the preload currents (scalar arithmetic, the same bits
# everywhere: an integer-valued current is a shared integer constant in CasADi's C)
DYNAMICS = ("m", "k", "b", "k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2")


def test_inputs_perturbed_by_a_few_ulps_give_an_equivalent_folder(fresh, tmp_path):
    params = load_params()
    perturbed = {k: v * (1 + 4e-16) if k in DYNAMICS else v for k, v in params.items()}
    assert all(perturbed[k] != params[k] for k in DYNAMICS)
    out = tmp_path / "perturbed"
    generate(perturbed, out)
    result = compare.compare_folders(fresh, out)
    # the parameter set differs, so does the MANIFEST's input hash; every other file is the
    # same skeleton with the same numbers within the tolerance
    assert result.differing == ["MANIFEST"], result.report()
    assert (out / "parameters.toml").read_bytes() != (fresh / "parameters.toml").read_bytes()
    # the design's conditioning amplifies the perturbation (to about 2e-11 in a controller
    # constant): it must stay well inside the tolerance
    assert 0 < result.largest and result.used < 0.5, result.report()


def _files(folder: Path) -> dict[str, bytes]:
    return compare.read_folder(folder)


def test_comparison_catches_a_small_change_in_one_number(fresh):
    files = _files(fresh)
    csv = files["closed_loop_reference.csv"].decode()
    lines = csv.splitlines(keepends=True)
    k = 123
    value = _numbers_of(lines[k])[2]
    changed = repr(float(value) * (1 + 1e-6))
    lines[k] = lines[k].replace(value, changed, 1)
    other = {**files, "closed_loop_reference.csv": "".join(lines).encode()}
    result = compare.compare_files(files, other)
    assert not result.equivalent and result.differing == ["closed_loop_reference.csv"]
    (diff,) = result.differences
    assert diff.kind == "numbers" and len(diff.numbers) == 1
    number = diff.numbers[0]
    assert (number.line, number.index) == (k + 1, 3)
    assert number.relative == pytest.approx(1e-6, rel=1e-3)
    text = result.report()
    assert "closed_loop_reference.csv" in text and f"line {k + 1}, number 3" in text
    # the same change below the tolerance, and rounding residue beside numbers of order one
    tiny = repr(float(value) * (1 + 1e-13))
    lines[k] = csv.splitlines(keepends=True)[k].replace(value, tiny, 1)
    assert compare.compare_files(
        files, {**files, "closed_loop_reference.csv": "".join(lines).encode()}
    ).equivalent
    row = "{ 0.0, 0.5173026712961789, 0.6223105967515211 },\n"
    residue = "{ 1.3e-17, 0.5173026712961789, 0.6223105967515211 },\n"
    assert compare.compare_files({"t.c": row.encode()}, {"t.c": residue.encode()}).equivalent
    alone = compare.compare_files({"t.c": b"a = 0.0;\n"}, {"t.c": b"a = 1.3e-17;\n"})
    assert not alone.equivalent


def test_comparison_catches_a_structural_change(fresh):
    files = _files(fresh)
    plant = files["plant.c"].decode()
    line = next(i for i, t in enumerate(plant.splitlines()) if "sin(" in t)
    other = {**files, "plant.c": plant.replace("sin(", "cos(", 1).encode()}
    del other["harness.c"]
    result = compare.compare_files(files, other, labels=("checked-in", "fresh"))
    kinds = {d.name: d.kind for d in result.differences}
    assert kinds == {"plant.c": "structure", "harness.c": "missing"}
    (structure,) = [d for d in result.differences if d.kind == "structure"]
    assert structure.line == line + 1 and "sin(" in structure.reference
    assert f"plant.c line {line + 1}" in result.report()
    # a size that changes is structure too; a version string is not a number
    assert compare.split_numbers("#define N 6 /* 3.8.2 */ x-1.5 (-2e-3)") == (
        "#define N 6 /* 3.8.2 */ x-\x00 (\x00)",
        ["1.5", "-2e-3"],
    )
    manifest = files["MANIFEST"].decode()
    edited = re.sub(r"^input_hash \w+", "input_hash 0", manifest, flags=re.M)
    result = compare.compare_files(files, {**files, "MANIFEST": edited.encode()})
    assert [d.kind for d in result.differences] == ["input hash"]
    other_files = re.sub(r"^file \w+ plant.c", "file 0 plant.c", manifest, flags=re.M)
    assert compare.compare_files(files, {**files, "MANIFEST": other_files.encode()}).equivalent


def test_check_needs_no_cache_and_imports_no_derivation(fresh, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(fresh, copy)
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("XDG_")}
    env["HOME"] = str(home)
    script = (
        "import sys\nfrom cabledamp.cli import main\n"
        "code = main(['generate', '--check', '--out', sys.argv[1]])\n"
        "print([m for m in ('sympy', 'casadi', 'numpy', 'jinja2') if m in sys.modules])\n"
        "sys.exit(code)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, str(copy)], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "up to date" in proc.stdout and proc.stdout.strip().endswith("[]"), proc.stdout
    # a no-op generation needs no cache either, and nothing is written below HOME
    cmd = [sys.executable, "-m", "cabledamp.cli", "generate", "--out", str(copy)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0 and "already up to date" in proc.stdout, proc.stdout
    assert list(home.iterdir()) == []


def test_noop_regeneration_is_skipped_and_a_damaged_file_is_restored(fresh, monkeypatch):
    import cabledamp.codegen.generate as gen

    params = load_params()

    def no_derivation(*args, **kwargs):
        raise AssertionError("an up-to-date folder must not be derived again")

    with monkeypatch.context() as m:
        m.setattr(gen, "build_sources", no_derivation)
        again = generate(params, fresh)
        other = dict(params, b_L=params["b_L"] * 1.01)
        assert check(other, fresh).inputs_differ == ["the parameter set"]
    assert not again.written and again.as_dict()["up_to_date"]
    original = (fresh / "plant.c").read_bytes()
    (fresh / "plant.c").write_bytes(original + b"/* edited */\n")
    assert check(params, fresh).differing == ["plant.c"]
    redone = generate(params, fresh)
    assert redone.written
    assert (fresh / "plant.c").read_bytes() == original
    recorded = read_manifest(fresh)
    assert recorded.content_hash == redone.content_hash and "plant.c" in recorded.files


def test_check_command_lists_differing_files_and_exits_1(fresh, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(fresh, copy)
    report = tmp_path / "check.json"
    assert main(["generate", "--check", "--out", str(copy), "--json", str(report)]) == 0
    payload = json.loads(report.read_text())
    assert payload["differing"] == [] and payload["up_to_date"] and payload["content_hash"]
    h = copy / "controller.h"
    h.write_bytes(h.read_bytes().replace(b"CABLEDAMP_TS 0.001", b"CABLEDAMP_TS 0.002"))
    (copy / "harness.c").unlink()
    capsys.readouterr()
    assert main(["generate", "--check", "--out", str(copy), "--json", str(report)]) == 1
    out = capsys.readouterr().out
    assert "controller.h" in out and "harness.c" in out and "plant.c" not in out
    assert json.loads(report.read_text())["differing"] == ["controller.h", "harness.c"]
    # a MANIFEST recorded with other tool versions: the check names them
    shutil.rmtree(copy)
    shutil.copytree(fresh, copy)
    manifest = (copy / "MANIFEST").read_text()
    manifest = re.sub(r"^input_hash \w+", "input_hash 0", manifest, flags=re.M)
    manifest = re.sub(r"^input version sympy \S+", "input version sympy 0.1", manifest, flags=re.M)
    (copy / "MANIFEST").write_text(manifest)
    assert main(["generate", "--check", "--out", str(copy)]) == 1
    out = capsys.readouterr().out
    assert "MANIFEST" in out and "sympy" in out and "0.1 in the MANIFEST" in out
    assert main(["generate", "--regenerate", "--out", str(copy)]) == 2
    assert "--check" in capsys.readouterr().err


@pytest.mark.slow
def test_deep_check_compares_a_fresh_generation(fresh, tmp_path, capsys, monkeypatch):
    import cabledamp.codegen.generate as gen

    copy = tmp_path / "copy"
    shutil.copytree(fresh, copy)
    assert main(["generate", "--check", "--regenerate", "--out", str(copy)]) == 0
    assert "equivalent" in capsys.readouterr().out
    # a number 1e-6 off, with its MANIFEST entry rewritten: the plain check cannot see it
    test_c = copy / "test_cabledamp.c"
    text = test_c.read_text()
    value = next(v for v in _numbers_of(text) if abs(float(v)) > 1e-3)
    test_c.write_text(text.replace(value, repr(float(value) * (1 + 1e-6)), 1))
    sha = hashlib.sha256(test_c.read_bytes()).hexdigest()
    manifest = (copy / "MANIFEST").read_text()
    manifest = re.sub(
        r"^file \w+ test_cabledamp.c", f"file {sha} test_cabledamp.c", manifest, flags=re.M
    )
    (copy / "MANIFEST").write_text(manifest)
    assert main(["generate", "--check", "--out", str(copy)]) == 0
    capsys.readouterr()

    def copy_of_fresh(params, out, options=None, force=False):
        shutil.copytree(fresh, out)
        return gen.Result(Path(out), "", sorted(p.name for p in fresh.iterdir()), written=True)

    monkeypatch.setattr(gen, "generate", copy_of_fresh)
    report = tmp_path / "deep.json"
    args = ["generate", "--check", "--regenerate", "--out", str(copy), "--json", str(report)]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "test_cabledamp.c: 1 number(s) differ" in out and "relative 1e-06" in out
    payload = json.loads(report.read_text())
    assert payload["differing"] == ["test_cabledamp.c"]
    assert payload["comparison"]["differences"][0]["numbers"][0]["line"] > 1


def test_bad_parameter_file_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(load_params()).replace("k = 4604.75", "k = -1.0"))
    out = tmp_path / "never"
    assert main(["generate", "--params", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "'k'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
