"""jiwoa.program_store: exported programs on disk, compiled in a later process without tracing.

Small shapes throughout (IWOA, population 8, 20 steps, F8 3-D, 4 trials). The processes that
show the warm path run on a copy of the package, so that edits made to the checkout while the
suite runs cannot change the code under test between the two processes; the in-process tests
hold the check that the package's files did not change (tested on its own below) for the
same reason.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental.compilation_cache import compilation_cache as cc

from jiwoa import algorithms, compilation, core, pipeline, problems, program_key, program_store
from jiwoa.keys import sharded_trial_keys
from jiwoa.problems import functions
from jiwoa.uav import planning
from jiwoa.uav.path import CostParams, PathConfig, PathTerms
from jiwoa.uav.scene import parse_scene
from tests.helpers import TINY_SCENE_RAW

PACKAGE = Path(program_key.PACKAGE_ROOT)


def _package_copy(dest: Path) -> Path:
    """A copy of the installed package under ``dest`` (``dest/jiwoa``); returns ``dest``."""
    shutil.copytree(PACKAGE, dest / "jiwoa", ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _iwoa_f8(population_size=8, num_trials=4, name="F8"):
    opt, params = algorithms.get("iwoa").build(population_size=population_size, num_steps=20)
    problem, params = core.prepare(opt, problems.get(name), params)
    return opt, sharded_trial_keys(3, num_trials), problem, params


def _digest(tree) -> str:
    leaves = [np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(
        getattr(x, "dtype", np.float32), jax.dtypes.extended) else x)
        for x in jax.tree_util.tree_leaves(tree)]
    h = hashlib.sha256()
    for leaf in leaves:
        h.update(str((leaf.shape, leaf.dtype.str)).encode())
        h.update(np.ascontiguousarray(leaf).tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------------------------
# (a) a warm process loads without tracing and gives the same bits

_CHILD = textwrap.dedent("""
    import hashlib, json, sys
    import jax, numpy as np
    import jiwoa
    from jiwoa import algorithms, compilation, core, problems, program_key, program_store
    from jiwoa.keys import sharded_trial_keys
    traced = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, seconds, **kw: traced.append(kw.get("fun_name"))
        if event == "/jax/core/compile/jaxpr_trace_duration" else None)
    jiwoa.enable_compilation_cache(min_compile_seconds=0)
    opt, params = algorithms.get("iwoa").build(population_size=8, num_steps=20)
    problem, params = core.prepare(opt, problems.get("F8"), params)
    keys = sharded_trial_keys(3, 4)
    compiled, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    state, trace = compiled(keys, problem, params)
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((state, trace)):
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.extended):
            leaf = jax.random.key_data(leaf)
        h.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    print(json.dumps({"info": info.to_json(), "store": program_store.counts(),
                      "cache": compilation.cache_counts(), "traced": traced,
                      "kinds": [type(state).__name__, type(trace).__name__,
                                type(trace.info).__name__],
                      "module": jiwoa.__file__, "digest": h.hexdigest()}))
""")


def _child(src: Path, cache: Path, cwd: Path, store: bool = True) -> dict:
    env = dict(os.environ, JIWOA_CACHE_DIR=str(cache), JAX_PLATFORMS="cpu",
               PYTHONPATH=str(src))
    env.pop("JIWOA_PROGRAM_STORE", None)
    if not store:
        env["JIWOA_PROGRAM_STORE"] = "off"
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                         env=env, cwd=cwd, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_warm_process_compiles_without_tracing_and_gives_the_same_bits(tmp_path):
    src = _package_copy(tmp_path / "src")
    cache = tmp_path / "cache"
    cold = _child(src, cache, tmp_path)
    assert cold["module"] == str(src / "jiwoa" / "__init__.py")
    assert cold["info"]["compile_traced"] is True
    assert cold["info"]["compile_source"] == "compiled"
    assert cold["store"]["traced"] == 1 and cold["store"]["written"] == 1
    assert "jiwoa_run_trials" in cold["traced"]
    assert compilation.cache_stats(cache)["exported"] == 1

    warm = _child(src, cache, tmp_path)
    assert warm["info"]["compile_traced"] is False
    assert warm["info"]["compile_source"] == "cache"            # XLA's store hit as well
    assert warm["cache"]["hits"] >= 1 and warm["cache"]["misses"] == 0
    assert warm["store"] == dict(cold["store"], traced=0, loaded=1, written=0)
    assert "jiwoa_run_trials" not in warm["traced"]              # run_batch was never traced
    assert warm["kinds"] == cold["kinds"] == ["WhaleState", "Trace", "WhaleInfo"]
    assert warm["digest"] == cold["digest"]                      # bit for bit

    # the traced path of before (the store off) computes the same bits
    before = _child(src, tmp_path / "other", tmp_path, store=False)
    assert before["info"]["compile_traced"] is True
    assert before["store"]["traced"] == 0 and not (tmp_path / "other" / "exported").exists()
    assert before["digest"] == cold["digest"]


# ----------------------------------------------------------------------------------------------
# In this process: the store on in a folder of its own, JAX's settings restored afterwards


_trace_names: list = []
_listening = []


def _on_duration(event, seconds, **kwargs):
    if event == "/jax/core/compile/jaxpr_trace_duration":
        _trace_names.append(kwargs.get("fun_name"))


@pytest.fixture
def store(tmp_path, monkeypatch):
    """The persistent cache and the store on in ``tmp_path/cache`` for one test."""
    if not _listening:
        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        _listening.append(True)
    monkeypatch.setattr(program_key, "sources_current", lambda: True)
    monkeypatch.delenv(program_store.ENV_STORE, raising=False)
    before = (jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir,
              jax.config.jax_persistent_cache_min_compile_time_secs)
    program_store.forget()
    path = compilation.enable_compilation_cache(tmp_path / "cache", min_compile_seconds=0)
    try:
        yield path
    finally:
        jax.config.update("jax_enable_compilation_cache", before[0])
        jax.config.update("jax_compilation_cache_dir", before[1])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[2])
        cc.reset_cache()
        program_store.forget()
        program_store.set_enabled(True)


def _as_new_process():
    """Forget every in-memory program (the store's, the programs jiwoa.pipeline shares within a
    process, JAX's): the next compile reads the stores on disk."""
    program_store.forget()
    pipeline.clear()
    jax.clear_caches()


def test_warm_compile_in_process_calls_no_jiwoa_python(store, monkeypatch):
    calls = []
    real_run = core.run

    def counting_run(*args, **kwargs):   # core.run_batch looks ``run`` up when it is traced
        calls.append(1)
        return real_run(*args, **kwargs)

    monkeypatch.setattr(core, "run", counting_run)
    opt, keys, problem, params = _iwoa_f8()
    first, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and calls
    expected = _digest(first(keys, problem, params))

    _as_new_process()
    calls.clear()
    _trace_names.clear()
    again, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert not info.traced and info.source == "cache"
    assert calls == [] and "jiwoa_run_trials" not in _trace_names
    out = again(keys, problem, params)
    assert isinstance(out[0], type(first(keys, problem, params)[0]))
    assert _digest(out) == expected
    assert info.to_json()["compile_traced"] is False


def test_an_equal_closure_built_again_shares_the_program(store):
    """Two fitness closures of equal contents are two objects (two argument trees) with one
    key: the second compile takes the first one's export, and its result takes its own tree."""
    opt, keys, _, params = _iwoa_f8()

    def shifted_f8():
        problem = problems.get("F8")
        fitness = functions.make_shifted(problem.fitness, np.array([0.3, 0.4, 0.5]),
                                         np.asarray(problem.argmin))
        return core.prepare(opt, dataclasses.replace(problem, fitness=fitness), params)[0]

    first, second = shifted_f8(), shifted_f8()
    assert first.fitness is not second.fitness
    c1, info1 = core.run_batch_program.compile(2, opt, keys, first, params)
    c2, info2 = core.run_batch_program.compile(2, opt, keys, second, params)
    assert info1.traced and not info2.traced
    assert _digest(c2(keys, second, params)) == _digest(c1(keys, first, params))
    with pytest.raises(TypeError, match="compiled for arguments"):
        c2(keys, first, params)   # like a jax Compiled: the tree it was compiled for


def test_the_planner_outputs_come_back_as_their_pytrees(store):
    """PathTerms, tuples and the planner's arrays rebuilt from the stored output structure;
    ``refine=None`` is a static None, and the plan's curve-only trace has no info leaves."""
    scene = parse_scene(TINY_SCENE_RAW)
    small = dict(config=PathConfig(num_waypoints=4, num_samples=32), cost=CostParams(d_min=1.0),
                 population_size=12, num_steps=15, num_trials=2, seed=3, compile="fast")
    before = program_store.counts()
    cold = planning.plan("iwoa", scene, **small)
    assert program_store.counts()["written"] == before["written"] + 1
    _as_new_process()
    warm = planning.plan("iwoa", scene, **small)
    assert program_store.counts()["loaded"] == before["loaded"] + 1
    assert isinstance(warm.terms, PathTerms) and warm.compile_source == "cache"
    for a, b in zip(cold.terms, warm.terms):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(cold.waypoints, warm.waypoints)
    np.testing.assert_array_equal(cold.curves, warm.curves)


def test_output_structures_pickle_through_the_restricted_reader():
    opt, keys, problem, params = _iwoa_f8()
    shapes = jax.eval_shape(lambda k, p, q: core.run_batch(opt, k, p, q, "curve"), keys,
                            problem, params)
    for tree in (jax.tree_util.tree_structure(shapes),   # Trace(curve, info=None)
                 jax.tree_util.tree_structure((1, None, [2, {"b": 3, "a": (4,)}])),
                 jax.tree_util.tree_structure(PathTerms(*range(15)))):
        blob = program_store._tree_bytes(tree)
        assert blob is not None and program_store._read_tree(blob) == tree
    # anything but PyTreeDef and jiwoa's classes is refused when read back
    with pytest.raises(pickle.UnpicklingError):
        program_store._read_tree(pickle.dumps(print))
    with pytest.raises(pickle.UnpicklingError):
        program_store._read_tree(pickle.dumps(functions.hartmann3))   # a function, not a class


# ----------------------------------------------------------------------------------------------
# (b) the key follows every byte of the package


@pytest.mark.parametrize("relative", ["__init__.py", "compilation.py", "program_store.py",
                                      "problems/functions.py", "uav/path.py",
                                      "data/paper_tables.json"])
def test_editing_one_byte_of_any_file_changes_the_source_digest(tmp_path, relative):
    root = _package_copy(tmp_path / "a") / "jiwoa"
    moved = _package_copy(tmp_path / "b") / "jiwoa"
    digest = program_key.source_digest(root)
    assert program_key.source_digest(moved) == digest   # the folder's place does not count
    path = root / relative
    data = bytearray(path.read_bytes())
    i = len(data) // 2
    data[i] = ord("#") if data[i] != ord("#") else ord(" ")   # same length, one byte
    path.write_bytes(bytes(data))
    assert program_key.source_digest(root) != digest
    path.write_bytes(bytes(data[:i] + data[i + 1:]))          # one byte fewer
    assert program_key.source_digest(root) != digest


def test_the_digest_counts_new_files_and_ignores_bytecode(tmp_path):
    root = _package_copy(tmp_path / "a") / "jiwoa"
    digest = program_key.source_digest(root)
    (root / "uav" / "__pycache__").mkdir(exist_ok=True)
    (root / "uav" / "__pycache__" / "path.cpython-311.pyc").write_bytes(b"\0" * 16)
    (root / "notes.txt").write_text("not source")
    assert program_key.source_digest(root) == digest
    (root / "uav" / "new_module.py").write_text("")
    assert program_key.source_digest(root) != digest
    (root / "uav" / "new_module.py").unlink()
    (root / "uav" / "path.py").rename(root / "uav" / "path2.py")   # same bytes, another name
    assert program_key.source_digest(root) != digest


def test_a_changed_file_turns_the_store_off_for_the_process(store, monkeypatch):
    monkeypatch.undo()   # the real check
    monkeypatch.setattr(program_key, "_sources_changed", False)
    monkeypatch.setattr(program_key, "_STATS", program_key._STATS[:-1] + (("x", 0, 0, 0),))
    opt, keys, problem, params = _iwoa_f8()
    assert program_key.program_key(core.run_batch_program, 2, opt, keys, problem,
                                     params) is None
    written = program_store.counts()["written"]
    _, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and program_store.counts()["written"] == written
    assert program_store.entries(store / program_store.SUBDIR) == []


def test_the_key_follows_level_statics_shapes_dtypes_and_tracing_options(monkeypatch):
    monkeypatch.setattr(program_key, "sources_current", lambda: True)
    prog = core.run_batch_program
    opt, keys, problem, params = _iwoa_f8()
    key = program_key.program_key(prog, 2, opt, keys, problem, params)
    assert key is not None
    # equal values built again: the same key
    opt2, keys2, problem2, params2 = _iwoa_f8()
    assert program_key.program_key(prog, 2, opt2, keys2, problem2, params2) == key
    others = {
        "level": program_key.program_key(prog, 3, opt, keys, problem, params),
        "population": program_key.program_key(prog, 2, _iwoa_f8(10)[0], keys, problem,
                                                params),
        "trials": program_key.program_key(prog, 2, opt, sharded_trial_keys(3, 5), problem,
                                            params),
        "function": program_key.program_key(prog, 2, opt, keys,
                                              _iwoa_f8(name="F7")[2], params),
        "optimum": program_key.program_key(prog, 2, opt, keys,
                                             dataclasses.replace(problem, optimum=0.0), params),
        "weak type": program_key.program_key(prog, 2, opt, keys, problem,
                                               params._replace(b=1.0)),
        "name": program_key.program_key(
            compilation.Program(core.run_batch, static_argnums=0, name="other"), 2, opt, keys,
            problem, params),
    }
    with jax.enable_x64(True):
        others["x64"] = program_key.program_key(prog, 2, opt, keys, problem, params)
        problem64, params64 = core.prepare(opt, problems.get("F8"), None, "float64")
        others["float64"] = program_key.program_key(prog, 2, opt, keys, problem64, params64)
    assert all(v is not None for v in others.values()), others
    assert len(set(others.values()) | {key}) == len(others) + 1, others


def test_a_closure_is_keyed_by_the_contents_of_its_cells():
    base = functions.hartmann3
    one = functions.make_shifted(base, np.array([0.1, 0.2, 0.3]), np.zeros(3))
    same = functions.make_shifted(base, np.array([0.1, 0.2, 0.3]), np.zeros(3))
    other = functions.make_shifted(base, np.array([0.1, 0.2, 0.30000001]), np.zeros(3))
    assert program_key.token(one) is not None
    assert program_key.token(one) == program_key.token(same)
    assert program_key.token(one) != program_key.token(other)
    assert program_key.token(problems.family_fitness(30)) is not None
    assert program_key.token(problems.get("F3r").fitness) != program_key.token(
        problems.get("F4r").fitness)


# ----------------------------------------------------------------------------------------------
# (c) anything outside jiwoa keeps the traced path


def _users_fitness(x):
    return jnp.sum(x ** 2)


@pytest.mark.parametrize("value", [
    _users_fitness,                                      # a user's function
    lambda x: x,                                         # a lambda from outside jiwoa
    functions.make_shifted(_users_fitness, np.zeros(2), np.zeros(2)),   # jiwoa's closure of it
    (1, 2, object()),                                    # an arbitrary object
    np.array([None]),                                    # an object array
    jnp.sum,                                             # JAX's own functions are not jiwoa's
    jax.random.key(0),                                   # keys as constants
])
def test_values_outside_the_whitelist_have_no_token(value):
    assert program_key.token(value) is None


def test_whitelisted_values_have_tokens_that_tell_them_apart():
    values = [None, True, 1, 1.0, -0.0, 0.0, float("nan"), "1", b"1", (1,), [1], {"a": 1},
              frozenset({1}), np.float32(1), np.int32(1), np.array([1.0]),
              np.array([1.0], np.float32), np.dtype("float32"), float, np.float32,
              PathConfig(), PathConfig(num_waypoints=5), CostParams(), functions.hartmann3,
              functions.shekel5]
    tokens = [program_key.token(v) for v in values]
    assert None not in tokens
    assert len(set(tokens)) == len(tokens)


def test_a_users_fitness_does_not_use_the_store(store):
    opt, params = algorithms.get("iwoa").build(population_size=8, num_steps=20)
    problem = core.box_problem([(-1.0, 1.0)] * 3, _users_fitness, name="mine")
    problem, params = core.prepare(opt, problem, params)
    keys = sharded_trial_keys(3, 4)
    assert program_key.program_key(core.run_batch_program, 2, opt, keys, problem,
                                     params) is None
    before = program_store.counts()
    compiled, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    after = program_store.counts()
    assert info.traced and after["refused"] == before["refused"] + 1
    assert (after["traced"], after["written"]) == (before["traced"], before["written"])
    assert program_store.entries(store / program_store.SUBDIR) == []
    assert compiled(keys, problem, params)[0].best_fitness.shape == (4,)
    # a user's Program around jiwoa's values: not jiwoa's function either
    mine = compilation.Program(lambda o, k, p, q: core.run_batch(o, k, p, q), static_argnums=0)
    _, f8, p8 = _iwoa_f8()[1:]
    assert program_key.program_key(mine, 2, opt, keys, f8, p8) is None


# ----------------------------------------------------------------------------------------------
# (d) a damaged entry is compiled again and rewritten


def _damage_flip(data: bytes) -> bytes:
    i = len(data) // 2
    return data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]


def _damage_foreign_tree(data: bytes) -> bytes:
    """A well-formed entry whose tree names another module (a checksum that matches)."""
    body = data[len(program_store.MAGIC) + 32:]
    n_key, n_tree, _ = __import__("struct").unpack("<QQQ", body[:24])
    key = body[24:24 + n_key].decode()
    exported = body[24 + n_key + n_tree:]
    return program_store._pack(key, pickle.dumps(os.getcwd), exported)


@pytest.mark.parametrize("damage", [
    lambda d: d[: len(d) // 3],      # truncated
    _damage_flip,                    # one byte changed
    lambda d: b"",                   # empty
    _damage_foreign_tree,            # a tree of another module
], ids=["truncated", "flipped", "empty", "foreign"])
def test_a_damaged_entry_is_recompiled_and_rewritten(store, damage):
    opt, keys, problem, params = _iwoa_f8()
    compiled, _ = core.run_batch_program.compile(2, opt, keys, problem, params)
    expected = _digest(compiled(keys, problem, params))
    (entry,) = program_store.entries(store / program_store.SUBDIR)
    good = entry.read_bytes()
    entry.write_bytes(damage(good))

    _as_new_process()
    before = program_store.counts()
    compiled, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    after = program_store.counts()
    assert after["damaged"] == before["damaged"] + 1
    assert info.traced and after["written"] == before["written"] + 1
    program_store._unpack(entry.read_bytes(), entry.stem)   # rewritten whole (no raise)
    assert _digest(compiled(keys, problem, params)) == expected

    _as_new_process()
    _, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert not info.traced


# ----------------------------------------------------------------------------------------------
# Accounting, switches, threads


def test_cache_stats_and_clear_cache_count_the_exported_programs(store):
    opt, keys, problem, params = _iwoa_f8()
    core.run_batch_program.compile(2, opt, keys, problem, params)
    stats = compilation.cache_stats(store)
    assert stats["exported"] == 1 and stats["entries"] >= 1
    exported = sum(p.stat().st_size for p in (store / "exported").iterdir())
    assert stats["bytes"] >= exported > 0
    assert compilation.clear_cache(store)["exported"] == 1
    assert not store.exists()
    assert compilation.cache_stats(store) == {"path": str(store), "entries": 0, "exported": 0,
                                              "bytes": 0}
    # forgotten in memory too: the next compile traces and writes again
    jax.clear_caches()
    _, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and len(program_store.entries(store / "exported")) == 1


@pytest.mark.parametrize("how", ["env", "argument"])
def test_the_store_alone_can_be_turned_off(store, monkeypatch, how):
    if how == "env":
        monkeypatch.setenv(program_store.ENV_STORE, "off")
    else:
        compilation.enable_compilation_cache(store, min_compile_seconds=0, store=False)
    assert program_store.store_dir() is None and compilation.cache_dir() == store
    opt, keys, problem, params = _iwoa_f8()
    _, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and not (store / "exported").exists()


def test_no_store_without_the_persistent_cache(store):
    jax.config.update("jax_enable_compilation_cache", False)   # the fixture restores it
    assert program_store.store_dir() is None
    opt, keys, problem, params = _iwoa_f8()
    _, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and not (store / "exported").exists()


def test_two_threads_each_see_their_own_cache_hits(store):
    """One thread loads a program from the caches while another compiles a new one: each
    compile's source is its own (per-thread counts, not a process-wide difference)."""
    cached = _iwoa_f8()
    core.run_batch_program.compile(2, *cached)
    _as_new_process()
    fresh = _iwoa_f8(population_size=10)
    start = threading.Barrier(2)
    infos = {}

    def compile_one(name, args):
        start.wait()
        infos[name] = core.run_batch_program.compile(2, *args)[1]

    threads = [threading.Thread(target=compile_one, args=("cached", cached)),
               threading.Thread(target=compile_one, args=("fresh", fresh))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert (infos["cached"].source, infos["cached"].traced) == ("cache", False)
    assert (infos["fresh"].source, infos["fresh"].traced) == ("compiled", True)


def test_a_program_that_cannot_be_exported_takes_the_traced_path(store, monkeypatch):
    def refuse(*args, **kwargs):
        raise ValueError("not exportable")

    monkeypatch.setattr(jax.export, "export", refuse)
    opt, keys, problem, params = _iwoa_f8()
    refused = program_store.counts()["refused"]
    compiled, info = core.run_batch_program.compile(2, opt, keys, problem, params)
    assert info.traced and program_store.counts()["refused"] == refused + 1
    assert compiled(keys, problem, params)[0].best_fitness.shape == (4,)
    assert program_store.entries(store / "exported") == []
