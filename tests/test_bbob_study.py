"""The BBOB study (`jiwoa bench` on a ``suite = "bbob"`` file): the suite layout against
:func:`bbob.evaluate`, runtimes / ERT / ECDF against plain-Python oracles, the study program
against independent runs of the same keys, resume, the report, and bad files."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import jiwoa
from jiwoa import core
from jiwoa.experiments import bbob_report, bbob_study
from jiwoa.experiments.reproduce import Settings, reproduce
from jiwoa.experiments.bbob_config import (ConfigError, arm_shape, load_bbob_config,
                                           parse_bbob_config)
from jiwoa.experiments.study import Arm
from jiwoa.problems import bbob

SMALL = {"suite": "bbob", "name": "small", "dims": [2], "functions": [1, 21, 22],
         "instances": "1-2", "budget": 60, "reference": "de", "algorithms": ["de", "abc"]}


@pytest.mark.parametrize("fid", [1, 7, 21, 22, 24])
@pytest.mark.parametrize("dim", [2, 5])
def test_suite_layout_gives_evaluate_bit_for_bit(fid, dim):
    """The padded instance (Gallagher's peaks to 101, heights 0) and the switch over the suite's
    functions give the values of bbob.evaluate, bit for bit, in float64."""
    fids = (1, 7, 21, 22, 24)
    x = np.random.default_rng(fid + 100 * dim).uniform(-5, 5, (9, dim))
    with jax.enable_x64(True):
        want = np.asarray(bbob.batch_evaluator(fid)(x, bbob.instance(fid, 2, dim)))
        data = bbob.SuiteData(np.int32(fids.index(fid)), bbob.suite_instance(fid, 2, dim))
        got = jax.jit(jax.vmap(bbob.suite_fitness(fids), in_axes=(0, None)))(x, data)
        np.testing.assert_array_equal(np.asarray(got), want)
    assert bbob.suite_instance(fid, 2, dim).peaks.shape == (bbob.SUITE_PEAKS, dim)


def test_runtimes_ert_and_ecdf_match_plain_loops():
    rng = np.random.default_rng(0)
    errors = np.minimum.accumulate(10.0 ** rng.uniform(-9, 3, (3, 2, 4, 40)), axis=-1)
    initial, per_step = 30, 12
    targets = np.array([1e2, 1.0, 1e-3, 1e-8])
    rt = bbob_study.runtimes(errors, initial, per_step, targets)
    for idx in np.ndindex(errors.shape[:-1]):
        for k, target in enumerate(targets):
            steps = [t for t in range(errors.shape[-1]) if errors[idx][t] <= target]
            want = initial + steps[0] * per_step if steps else np.inf
            assert rt[idx + (k,)] == want
    spent = initial + 39 * per_step
    e = bbob_study.ert(rt[0, 0], spent)            # runs axis -2: [4 runs, T]
    for k in range(len(targets)):
        col = rt[0, 0, :, k]
        ok = np.isfinite(col)
        want = (np.sum(col[ok]) + spent * np.sum(~ok)) / ok.sum() if ok.any() else np.inf
        assert e[k] == pytest.approx(want)
    dim, points = 2, np.array([1.0, 20.0, 100.0, 1e6])
    got = bbob_study.ecdf(rt, dim, points)
    for j, x in enumerate(points):   # every function weighs the same
        per_f = [np.mean(rt[f] <= x * dim) for f in range(rt.shape[0])]
        assert got[j] == pytest.approx(np.mean(per_f))
    assert np.all(np.diff(got) >= 0)


def test_sign_test():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 2.0, 5.0, 0.0])
    wins, losses, p = bbob_study.sign_test(a, b)
    assert (wins, losses) == (2, 1) and p == pytest.approx(1.0)
    assert bbob_study.sign_test(a, a) == (0, 0, 1.0)


def test_budget_sets_the_steps():
    """steps = floor((budget D - initial) / per_step): ABC evaluates two sites per step."""
    for name, dim in (("abc", 3), ("cmaes", 5), ("de", 2)):
        opt, _, initial, per_step = arm_shape(Arm(name, name), dim, 2000)
        assert initial + opt.num_steps * per_step <= 2000 * dim
        assert initial + (opt.num_steps + 1) * per_step > 2000 * dim
    opt, _, _, _ = arm_shape(Arm("cmaes", "cmaes"), 5, 2000)
    assert opt.population_size == 4 + int(3 * np.log(5))
    opt, _, _, _ = arm_shape(Arm("x", "de", {"population_size": 12}), 5, 2000)
    assert opt.population_size == 12


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("bbob")
    config = parse_bbob_config(dict(SMALL), "small.toml")
    path = bbob_report.run_bbob(config, out)
    return config, out, path


def test_study_runs_match_independent_runs(small_study):
    """Each run of the study program is the run jiwoa.run makes on bbob.problem with the same
    key (float64): the program's lax.map, switch and vmaps change nothing but the rounding."""
    config, out, _ = small_study
    with jax.enable_x64(True):
        results, _, resumed = bbob_study.run_jobs(config, out)
        assert resumed == 2   # both cells loaded back
        keys = bbob_study.suite_keys(config.seed, config.functions, config.instances, 1)
        for label in ("de", "abc"):
            res = results[(label, 2)]
            opt, params, _, _ = arm_shape(Arm(label, label), 2, config.budget)
            for a, fid in enumerate(config.functions):
                for b, iid in enumerate(config.instances):
                    prob, prm = core.prepare(opt, bbob.problem(fid, iid, 2), params, "float64")
                    state, _ = jax.jit(lambda k, p, q: core.run(opt, k, p, q))(
                        keys[a, b, 0], prob, prm)
                    want = float(state.best_fitness) - float(prob.data.f_opt)
                    np.testing.assert_allclose(res.final_error[a, b, 0], want, rtol=1e-9,
                                               atol=1e-12)


def test_report_and_outputs(small_study):
    config, out, path = small_study
    text = path.read_text()
    for piece in ("## Verdict on de", "## 2-D", "ECDF at budget", "ERT / D to f - f_opt <= 0.01",
                  "Rank tests of de against each arm", "Friedman test", "## Timing",
                  "f21 gallagher_101", "![ECDFs 2-D](ecdf_d02.png)"):
        assert piece in text, piece
    assert (out / "ecdf_d02.png").stat().st_size > 5000
    data = json.loads((out / "results.json").read_text())
    assert data["config"]["suite"] == "bbob" and data["figures"] == ["ecdf_d02.png"]
    rows = {r["label"]: r for r in data["dims"]["2"]["summary"]}
    assert set(rows) == {"de", "abc"} and 0 <= rows["de"]["ecdf_end"] <= 1
    lines = (out / "table.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 3 * len(bbob_report.TABLE_TARGETS)
    assert not [p for p in out.rglob(".*")]


def _bad(**change):
    raw = dict(SMALL)
    raw.update(change)
    for k in [k for k, v in change.items() if v is None]:
        raw.pop(k)
    return raw


@pytest.mark.parametrize("change,match", [
    ({"trials": 3}, "unknown key 'trials'"),
    ({"suite": "cec"}, "'suite' must be \"bbob\""),
    ({"dims": [1, 5]}, "'dims': 1 is out of range"),
    ({"functions": "0-3"}, "'functions': 0 is out of range"),
    ({"functions": "5-3"}, "'functions' must be"),
    ({"instances": [1, 1]}, "lists a value twice"),
    ({"budget": 0}, "'budget'"),
    ({"budget": 5}, "does not cover"),
    ({"reference": "iwoa"}, "'reference' must be one of the arm labels"),
    ({"algorithms": ["nope"]}, "unknown algorithm 'nope'"),
    ({"algorithms": [], "arms": [{"algorithm": "de", "options": {"num_steps": 3}}]},
     "num_steps is set by the budget"),
    ({"algorithms": [], "arms": [{"algorithm": "de", "options": {"F": 5.0}}]}, "F"),
    ({"dtype": "float16"}, "'dtype'"),
])
def test_bad_files_are_refused_before_compiling(change, match):
    with pytest.raises(ConfigError, match=match):
        parse_bbob_config(_bad(**change), "bad.toml")


def test_cli_refuses_trials_on_a_bbob_file(tmp_path):
    path = tmp_path / "b.toml"
    path.write_text('suite = "bbob"\nalgorithms = ["de"]\ndims = [2]\n')
    proc = subprocess.run([sys.executable, "-m", "jiwoa.cli", "bench", "--config", str(path),
                           "--out", str(tmp_path / "o"), "--trials", "3"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "--trials and --steps do not apply to a BBOB study" in proc.stderr


def test_shipped_config_parses():
    config = load_bbob_config(Path(__file__).resolve().parents[1] / "configs" / "bbob.toml")
    assert config.dims == (2, 3, 5, 10, 20) and config.instances == tuple(range(1, 16))
    assert {a.algorithm for a in config.arms} == set(jiwoa.algorithms.names())
    assert config.reference == "iwoa" and config.budget == 2000


def test_reproduce_writes_the_bbob_section(tmp_path):
    """`jiwoa reproduce` runs configs/bbob.toml (here cut to 2-D, one instance, two arms) and
    puts its report, demoted, in the main one."""
    settings = Settings(num_trials=3, num_steps=5, sweep_trials=2, functions=("F8",),
                        shifted=(), plans=(), bbob_dims=(2,), bbob_instances=(1,),
                        bbob_arms=("iwoa", "de"))
    path = reproduce(tmp_path, settings)
    text = path.read_text()
    assert "## bbob (folder `bbob/`)" in text and "### Verdict on iwoa" in text
    assert "](bbob/ecdf_d02.png)" in text and (tmp_path / "bbob" / "ecdf_d02.png").exists()
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["bbob"]["config"]["dims"] == [2]
