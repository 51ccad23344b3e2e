"""`jiwoa bench`: experiment-file validation before compiling, outputs, resume."""

import json
from pathlib import Path

import numpy as np
import pytest

from jiwoa import compilation
from jiwoa.experiments import study
from jiwoa.experiments.bench import run_experiment
from jiwoa.experiments.config import ConfigError, load_config, parse_config

CONFIGS = sorted(p for p in (Path(__file__).parent.parent / "configs").glob("*.toml")
                 if not p.name.startswith("plan_")   # plan files: tests/test_uav_planning.py
                 and p.name != "bbob.toml")           # the BBOB study: tests/test_bbob_study.py

BASE = {"functions": ["F8", "F9"], "algorithms": ["woa", "iwoa"], "num_trials": 4,
        "num_steps": 15, "population_size": 8, "reference": "iwoa"}


def _compiles():
    return compilation.compile_count()


@pytest.mark.parametrize("change,match", [
    ({"colour": 1}, r"x\.toml: unknown key 'colour'; accepted: name, "),
    ({"num_trials": "50"}, r"key 'num_trials' must be a int; got str"),
    ({"num_trials": 0}, r"key 'num_trials' must be a positive integer"),
    ({"num_steps": -3}, r"key 'num_steps' must be a positive integer"),
    ({"population_size": 1}, r"population_size"),
    ({"seed": -1}, r"key 'seed' must be >= 0"),
    ({"dtype": "float16"}, r"key 'dtype' must be one of float32, float64"),
    ({"functions": ["F1", "F99"]}, r"unknown function 'F99'; accepted: F1, F2"),
    ({"functions": []}, r"key 'functions' must be a non-empty list"),
    ({"algorithms": ["woa", "sa"]}, r"unknown algorithm 'sa'; accepted: .*iwoa"),
    ({"reference": "pso"}, r"key 'reference' must be one of the arm labels"),
    ({"paper": "table_9"}, r"key 'paper' must be one of"),
    ({"arms": [{"label": "x", "algorithm": "iwoa", "options": {"weight": "cubic"}}]},
     r"arm 'x': weight of algorithm 'iwoa' must be one of"),
    ({"arms": [{"label": "x", "algorithm": "iwoa", "options": {"p_alpha": 3.0}}]},
     r"arm 'x': p_alpha must be in \[0, 1\]"),
    ({"arms": [{"label": "x", "algorithm": "iwoa", "speed": 1}]}, r"arms\[0\]: unknown key"),
    ({"arms": [{"label": "woa", "algorithm": "woa"}]}, r"two arms share a label"),
])
def test_bad_experiment_files_fail_before_compiling(change, match):
    before = _compiles()
    with pytest.raises(ConfigError, match=match):
        parse_config({**BASE, **change}, "x.toml")
    assert _compiles() == before


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "missing.toml")


def test_run_writes_outputs_and_resumes_with_identical_numbers(tmp_path):
    config = parse_config(dict(BASE), "small.toml")
    out = tmp_path / "run"
    run_experiment(config, out)
    first = json.loads((out / "results.json").read_text())
    assert first["groups_resumed"] == 0
    assert {(c["arm"], c["problem"]) for c in first["cells"]} == {
        (a, f) for a in ("woa", "iwoa") for f in ("F8", "F9")}
    assert (out / "table.csv").read_text().count("\n") == 1 + 4
    text = (out / "REPORT.md").read_text()
    assert "### F8" in text and "Friedman" in text and "Success rate" in text
    for fig in first["figures"]:
        assert (out / fig).stat().st_size > 1000
    # a second run loads every group and reports the same numbers
    before = _compiles()
    run_experiment(config, out)
    assert _compiles() == before
    second = json.loads((out / "results.json").read_text())
    assert second["groups_resumed"] == 2
    assert [c["final"] for c in second["cells"]] == [c["final"] for c in first["cells"]]
    # an interrupted run: one algorithm's file is missing -> only that one is recomputed
    (out / "cells" / "woa.npz").unlink()
    run_experiment(config, out)
    third = json.loads((out / "results.json").read_text())
    assert third["groups_resumed"] == 1
    np.testing.assert_allclose([c["final"] for c in third["cells"]],
                               [c["final"] for c in first["cells"]])
    # another seed does not reuse the files
    other = parse_config({**BASE, "seed": 1}, "small.toml")
    run_experiment(other, out)
    assert json.loads((out / "results.json").read_text())["groups_resumed"] == 0


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_are_valid(path):
    config = load_config(path)
    assert config.arms and config.functions


def test_compile_level_is_recorded_and_never_mixed_on_resume(tmp_path):
    """A resumed run never mixes cells compiled at different XLA levels; fast and full give
    the same numbers to float rounding."""
    out = tmp_path / "run"
    fast = parse_config({**BASE, "compile": "fast"}, "small.toml")
    run_experiment(fast, out)
    first = json.loads((out / "results.json").read_text())
    assert first["compile"]["mode"] == "fast"
    assert first["compile"]["opt_levels"] == {"woa": 2, "iwoa": 2}
    assert {c["opt_level"] for c in first["cells"]} == {2}
    full = parse_config({**BASE, "compile": "full"}, "small.toml")
    run_experiment(full, out)
    second = json.loads((out / "results.json").read_text())
    assert second["groups_resumed"] == 0          # recompiled, not loaded from the fast run
    assert {c["opt_level"] for c in second["cells"]} == {3}
    np.testing.assert_allclose([c["final"] for c in second["cells"]],
                               [c["final"] for c in first["cells"]], rtol=1e-5)
    # "auto" picks fast for this small batch: the full cells are not reused either
    auto = parse_config(dict(BASE), "small.toml")
    assert study.arm_level(auto.arms[0], auto.functions, num_trials=4, num_steps=15,
                           population_size=8) == 2
    with pytest.raises(ConfigError, match=r"key 'compile' must be one of auto, fast, full"):
        parse_config({**BASE, "compile": "O3"}, "small.toml")
