"""The command line starts without the heavy stacks (jiwoa/cli.py): ``--help``, ``--version``,
``jiwoa cache`` and argument errors answer without importing jax, NumPy, scipy, matplotlib or
tqdm, each in a new process (``sys.modules`` afterwards); and the jax-free copies it checks
against (:mod:`jiwoa.catalog`, :mod:`jiwoa.cache_folder`) equal their sources."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from jiwoa import cache_folder, catalog, compilation, problems, program_store
from jiwoa.uav import export
from jiwoa.version import __version__

HEAVY = ("jax", "jaxlib", "numpy", "scipy", "matplotlib", "tqdm", "optax")

# runs jiwoa.cli.main(argv) and prints, last, the exit status and the heavy modules loaded
PROBE = """
import json, sys
from jiwoa.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as stop:
    code = stop.code
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {heavy!r})
print(json.dumps({{"code": code, "heavy": heavy}}))
""".format(heavy=set(HEAVY))


def _probe(args, tmp_path, **env):
    proc = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path,
                          env={**os.environ, "JIWOA_CACHE_DIR": str(tmp_path / "cache"), **env})
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    return json.loads(lines[-1]), "\n".join(lines[:-1]), proc.stderr


def test_importing_the_cli_imports_no_heavy_module():
    code = ("import sys, jiwoa.cli; print(sorted(m for m in sys.modules "
            f"if m.split('.')[0] in {set(HEAVY)!r}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("args,code,match", [
    (["--help"], 0, "usage: jiwoa"),
    (["reproduce", "--help"], 0, "--functions"),
    (["bench", "--help"], 0, "--config"),
    (["plan", "--help"], 0, "--export-tolerance"),
    (["cache", "--help"], 0, "--clear"),
    (["--version"], 0, f"jiwoa {__version__}"),
    (["frobnicate"], 2, "invalid choice"),
    ([], 2, "the following arguments are required"),
    (["reproduce", "--trials", "0"], 2, "positive integer"),
    (["reproduce", "--functions", "F10"], 2, "unknown function 'F10'"),
    (["bench"], 2, "the following arguments are required: --config, --out"),
    (["bench", "--config", "missing.toml", "--out", "out"], 2,
     "jiwoa bench: error: missing.toml: no such file"),
    (["plan", "--config", "missing.toml", "--out", "out"], 2,
     "jiwoa plan: error: missing.toml: no such file"),
    (["plan", "--config", "p.toml", "--out", "out", "--export", "kml"], 2,
     "unknown export format 'kml'"),
    (["plan", "--config", "p.toml", "--out", "out", "--export-tolerance", "0"], 2,
     "expected a finite number of metres > 0"),
])
def test_help_version_and_argument_errors_answer_without_jax(tmp_path, args, code, match):
    out, stdout, stderr = _probe(args, tmp_path)
    assert out["code"] == code
    assert match in (stdout if code == 0 else stderr)
    assert out["heavy"] == []
    assert not (tmp_path / "out").exists()


def test_cache_command_answers_without_jax(tmp_path):
    folder = tmp_path / "cache" / "ab"
    folder.mkdir(parents=True)
    (folder / "x-cache").write_bytes(b"0" * 2048)
    out, stdout, _ = _probe(["cache"], tmp_path)
    assert out == {"code": 0, "heavy": []}
    assert stdout == f"{tmp_path / 'cache'}: holds 1 programs, 0.0 MiB"
    out, stdout, _ = _probe(["cache", "--clear"], tmp_path)
    assert out == {"code": 0, "heavy": []}
    assert stdout == f"{tmp_path / 'cache'}: deleted 1 programs, 0.0 MiB"
    assert not (tmp_path / "cache").exists()
    out, stdout, _ = _probe(["cache"], tmp_path, JIWOA_CACHE_DIR="off")
    assert out == {"code": 0, "heavy": []}
    assert stdout == "the compilation cache is off (JIWOA_CACHE_DIR='off')"


def test_python_dash_m_jiwoa_is_the_command_line():
    proc = subprocess.run([sys.executable, "-m", "jiwoa", "--version"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"jiwoa {__version__}"


def test_the_catalog_equals_its_sources():
    assert catalog.PROBLEM_NAMES == problems.names(rotated=True)
    assert catalog.PAPER_FUNCTIONS == problems.PAPER_FUNCTIONS
    assert catalog.SHIFTED_FUNCTIONS == problems.SHIFTED_FUNCTIONS
    assert catalog.ROTATED_FUNCTIONS == problems.ROTATED_FUNCTIONS
    assert catalog.EXPORT_FORMATS == export.FORMATS
    assert catalog.EXPORT_TOLERANCE == export.DEFAULT_TOLERANCE


@pytest.mark.parametrize("value", ["plan", "plan,wpl", " csv , plan,csv ", ["geojson", "csv"],
                                   "", " , ", "kml", "plan,kml", ["plan", "PLAN"], []])
def test_the_catalog_parses_export_formats_as_the_exporter_does(value):
    def outcome(parse):
        try:
            return parse(value, "export")
        except ValueError as err:
            return f"ValueError: {err}"
    assert outcome(catalog.parse_export_formats) == outcome(export.parse_formats)


def test_the_cache_folder_helpers_equal_compilations(monkeypatch, tmp_path):
    for env in (str(tmp_path / "x"), "off", "0", " None ", ""):
        monkeypatch.setenv("JIWOA_CACHE_DIR", env)
        assert cache_folder.default_cache_dir() == compilation.default_cache_dir()
    monkeypatch.delenv("JIWOA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_folder.default_cache_dir() == compilation.default_cache_dir()
    assert cache_folder.ENV_DIR == compilation.ENV_DIR
    assert cache_folder.EXPORTED_DIR == program_store.SUBDIR
    assert cache_folder.EXPORTED_SUFFIX == program_store.SUFFIX
    folder = tmp_path / "c"
    (folder / "d").mkdir(parents=True)
    (folder / "d" / "p-cache").write_bytes(b"12345")
    (folder / "d" / "p-atime").write_bytes(b"1")
    assert cache_folder.cache_stats(folder) == compilation.cache_stats(folder) == {
        "path": str(folder), "entries": 1, "exported": 0, "bytes": 6}
    (folder / program_store.SUBDIR).mkdir()
    (folder / program_store.SUBDIR / ("k" + program_store.SUFFIX)).write_bytes(b"123")
    assert cache_folder.cache_stats(folder) == compilation.cache_stats(folder) == {
        "path": str(folder), "entries": 1, "exported": 1, "bytes": 9}
    assert cache_folder.cache_stats(tmp_path / "none") == compilation.cache_stats(
        tmp_path / "none")
    assert cache_folder.clear_cache(folder)["exported"] == 1 and not folder.exists()
