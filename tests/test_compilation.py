"""jiwoa.compilation: the optimisation level from the work, the persistent cache, the CLI."""

import gc
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jiwoa
from jiwoa import algorithms, cli, compilation, core, pipeline, problems

REPO = Path(__file__).resolve().parent.parent


def test_modes_and_the_auto_rule():
    assert compilation.choose_level("fast") == compilation.FAST_LEVEL == 2
    assert compilation.choose_level("full") == compilation.FULL_LEVEL == 3
    per_unit = compilation.SECONDS_PER_UNIT["population"]
    edge = compilation.AUTO_FULL_SECONDS / per_unit
    assert compilation.choose_level("auto", "population", 0.99 * edge) == 2
    assert compilation.choose_level("auto", "population", 1.01 * edge) == 3
    # the README example compiles fast, IWOA at 5,000 trials (F1 30-D x 30 x 500) in full
    assert compilation.choose_level("auto", "population", 50 * 500 * 30 * 10) == 2
    assert compilation.choose_level("auto", "population", 5000 * 500 * 30 * 30) == 3
    for bad in ("O3", "", None, 3, "FAST"):
        with pytest.raises(ValueError, match=r"compile must be one of 'auto', 'fast', 'full'"):
            compilation.check_mode(bad)


def test_bad_compile_mode_fails_before_compiling():
    before = compilation.compile_count()
    with pytest.raises(ValueError, match="compile must be one of"):
        jiwoa.minimize(lambda x: jnp.sum(x ** 2), [(-1.0, 1.0)] * 2, num_steps=3,
                       compile="quick")
    opt = algorithms.get("woa").make(population_size=4, num_steps=3)
    with pytest.raises(ValueError, match="compile must be one of"):
        jiwoa.run_trials(opt, 0, problems.get("F1"), num_trials=2, compile="max")
    assert compilation.compile_count() == before


@pytest.mark.parametrize("algorithm", ["iwoa", "pso"])
def test_fast_and_full_give_the_same_numbers(algorithm):
    opt, params = algorithms.get(algorithm).build(population_size=10, num_steps=40)
    problem = problems.get("F9")
    out = {mode: jiwoa.run_trials(opt, 3, problem, params, num_trials=6, compile=mode)
           for mode in ("fast", "full")}
    (s_fast, t_fast), (s_full, t_full) = out["fast"], out["full"]
    np.testing.assert_allclose(np.asarray(t_fast.curve), np.asarray(t_full.curve), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(s_fast.best_position),
                               np.asarray(s_full.best_position), rtol=1e-5, atol=1e-6)
    levels = set(core.run_batch_program._jits)
    assert {2, 3} <= levels


def test_seed_keys_built_on_the_host_equal_jax_random_key():
    for x64 in (False, True):
        with jax.enable_x64(x64):
            for seed in (0, 1, 7, 2**31 - 1, 2**31, 2**32 + 5, 2**40, -1, -3, 2**62):
                want = jax.random.key_data(jax.random.key(seed))
                got = jax.random.key_data(core.as_key(seed))
                np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_trial_keys_on_the_host_equal_jax_fold_in():
    for seed in (0, 7, 2**31 - 1, -3):
        key = jax.random.key(seed)
        want = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(
            key, jnp.arange(33, dtype=jnp.uint32))
        np.testing.assert_array_equal(core.trial_key_data(key, 33),
                                      np.asarray(jax.random.key_data(want)))
        np.testing.assert_array_equal(np.asarray(jax.random.key_data(core.trial_keys(seed, 5))),
                                      np.asarray(jax.random.key_data(want))[:5])
    legacy = jax.random.PRNGKey(5)  # uint32[2]
    np.testing.assert_array_equal(
        core.trial_key_data(legacy, 4),
        np.asarray(jax.random.key_data(jax.vmap(jax.random.fold_in, in_axes=(None, 0))(
            jax.random.wrap_key_data(legacy), jnp.arange(4, dtype=jnp.uint32)))))


_CHILD = textwrap.dedent("""
    import json, sys
    import jax.numpy as jnp
    import jiwoa
    from jiwoa import compilation
    # every program is written (no minimum compile time): the second process must find all
    path = jiwoa.enable_compilation_cache(min_compile_seconds=0)
    src = "def {name}(x):\\n    return jnp.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1) ** 2)"
    scope = {"jnp": jnp}
    exec(src.format(name=sys.argv[1]), scope)   # a new function object each process
    res = jiwoa.minimize(scope[sys.argv[1]], [(-5.0, 5.0)] * 4, population_size=8,
                         num_steps=25, num_trials=3, seed=1)
    print(json.dumps({"path": str(path), "counts": compilation.cache_counts(),
                      "best": res.best_fitness.tolist()}))
""")


def _child(tmp_path, name, env_dir):
    env = dict(os.environ, JIWOA_CACHE_DIR=str(env_dir), JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _CHILD, name], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_rather_than_compiles(tmp_path):
    cache = tmp_path / "cache"
    first = _child(tmp_path, "rosenbrock", cache)
    assert first["path"] == str(cache)
    assert first["counts"]["misses"] >= 1          # the run's program was compiled and written
    assert compilation.cache_stats(cache)["entries"] >= 1
    # a new process, and a new function object (another name, the same code): loaded
    second = _child(tmp_path, "banana", cache)
    assert second["counts"]["hits"] >= 1
    assert second["counts"]["misses"] == 0
    assert second["best"] == first["best"]         # bit for bit
    # JIWOA_CACHE_DIR=off: nothing is enabled
    env = dict(os.environ, JIWOA_CACHE_DIR="off")
    out = subprocess.run([sys.executable, "-c",
                          "import jiwoa; print(jiwoa.enable_compilation_cache())"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert out.stdout.strip() == "None"


def test_importing_jiwoa_leaves_jax_config_alone():
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    code = ("import jax; before = (jax.config.jax_compilation_cache_dir, "
            "jax.config.jax_persistent_cache_min_compile_time_secs); import jiwoa; "
            "after = (jax.config.jax_compilation_cache_dir, "
            "jax.config.jax_persistent_cache_min_compile_time_secs); print(before == after)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.stdout.strip() == "True", out.stderr[-2000:]


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("JIWOA_CACHE_DIR", str(tmp_path / "x"))
    assert compilation.default_cache_dir() == tmp_path / "x"
    for off in ("off", "0", "", "None"):
        monkeypatch.setenv("JIWOA_CACHE_DIR", off)
        assert compilation.default_cache_dir() is None
    monkeypatch.delenv("JIWOA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert compilation.default_cache_dir() == tmp_path / "xdg" / "jiwoa" / "xla"
    with pytest.raises(ValueError, match="min_compile_seconds must be a number >= 0"):
        compilation.enable_compilation_cache(tmp_path / "y", min_compile_seconds=-1)


def test_cli_cache_command_reports_and_clears(monkeypatch, tmp_path, capsys):
    folder = tmp_path / "c"
    (folder / "sub").mkdir(parents=True)
    (folder / "abc-cache").write_bytes(b"x" * 2048)
    (folder / "abc-atime").write_bytes(b"t")
    monkeypatch.setenv("JIWOA_CACHE_DIR", str(folder))
    assert cli.main(["cache"]) == 0
    assert f"{folder}: holds 1 programs" in capsys.readouterr().out
    assert cli.main(["cache", "--clear"]) == 0
    assert "deleted 1 programs" in capsys.readouterr().out
    assert not folder.exists()
    monkeypatch.setenv("JIWOA_CACHE_DIR", "off")
    assert cli.main(["cache"]) == 0
    assert "off" in capsys.readouterr().out


def test_reporter_hears_every_compile():
    heard = []
    opt, params = algorithms.get("woa").build(population_size=4, num_steps=3)
    problem, params = core.prepare(opt, problems.get("F1"), params)
    keys = core.trial_keys(0, 2)
    with compilation.reporter(lambda label, info: heard.append((label, info))):
        compiled, info = core.run_batch_program.compile(2, opt, keys, problem, params,
                                                        label="woa on F1")
    assert [h[0] for h in heard] == ["woa on F1", "woa on F1"]
    assert heard[0][1] is None and heard[1][1] == info
    assert info.level == 2 and info.source in ("compiled", "cache") and info.seconds > 0
    state, _ = compiled(keys, problem, params)
    assert state.best_fitness.shape == (2,)


# ----------------------------------------------------------------------------------------------
# memory mappings: a long-lived process can release what it compiled

def _small_program(scale: float):
    program = compilation.Program(lambda x: jnp.sin(x) * scale + jnp.cos(x * scale),
                                  name="mappings")
    return program.compile(compilation.FAST_LEVEL, jnp.ones(5, jnp.float32))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/maps is Linux's")
def test_release_programs_frees_the_mappings_of_compiled_programs():
    count, limit = compilation.memory_mappings()
    assert 0 < count < limit
    # called, not compiled ahead: JAX's jit cache keeps each executable after the call
    programs = [compilation.Program(lambda x, s=float(k): jnp.sin(x) * s + jnp.cos(x * s),
                                    name="mappings") for k in range(1, 9)]
    for program in programs:
        program(compilation.FAST_LEVEL, jnp.ones(5, jnp.float32)).block_until_ready()
    held = compilation.memory_mappings()[0]
    assert held > count   # each executable maps its kernels on pages of its own
    gc.collect()
    assert compilation.memory_mappings()[0] >= held   # kept by the cache ...
    pipeline.release_programs()
    assert compilation.memory_mappings()[0] < held    # ... until released


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/maps is Linux's")
def test_compile_warns_once_near_the_limit_on_mappings(monkeypatch):
    monkeypatch.setattr(compilation, "WARN_MAPPINGS", 0.0)
    monkeypatch.setattr(compilation, "_warned_mappings", False)
    with pytest.warns(RuntimeWarning, match=r"vm.max_map_count.*release_programs"):
        _small_program(2.5)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _small_program(3.5)   # once per process
