"""jiwoa.pipeline: programs shared within a process, compiled ahead on a background thread,
and nothing left compiling after a cancel (a failed study, clear, the interpreter's exit)."""

import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa import compilation, pipeline


def _double(x):
    return 2.0 * x + 1.0


def _slow(x):
    """A program with some compile work (a scan over a small matmul chain)."""
    def body(c, _):
        return jnp.tanh(c @ c.T) @ c, None
    out, _ = jax.lax.scan(body, x, None, length=8)
    return out


@pytest.fixture
def ahead(monkeypatch):
    monkeypatch.setenv("JIWOA_PREFETCH", "1")   # conftest turns it off for the other tests
    pipeline.clear()
    yield
    pipeline.clear()


def test_a_program_compiled_once_is_shared_within_the_process(ahead):
    prog = compilation.Program(_double, name="double")
    x = np.arange(3, dtype=np.float32)
    first, info = pipeline.compile(prog, 0, x)
    again, shared = pipeline.compile(prog, 0, x + 5)          # same shapes: the same program
    assert again is first and shared.source == "shared" and shared.seconds == 0.0
    other, fresh = pipeline.compile(prog, 0, np.arange(4, dtype=np.float32))  # another shape
    assert other is not first and fresh.source != "shared"
    np.testing.assert_array_equal(np.asarray(first(x)), 2 * x + 1)


def test_prefetch_compiles_on_the_background_thread_and_compile_takes_it(ahead):
    prog = compilation.Program(_slow, name="slow")
    x = np.eye(4, dtype=np.float32)
    before = pipeline.stats()["ahead"]
    pipeline.prefetch(prog, 0, x)
    compiled, info = pipeline.compile(prog, 0, x)   # waits for the thread, or takes it over
    assert info.source != "shared"                  # the first use reports the compile itself
    np.testing.assert_allclose(np.asarray(compiled(x)), np.asarray(jax.jit(_slow)(x)),
                               rtol=1e-6)
    _, again = pipeline.compile(prog, 0, x)
    assert again.source == "shared"
    assert pipeline.stats()["ahead"] - before in (0, 1)


def test_prefetch_is_a_no_op_when_turned_off(monkeypatch):
    monkeypatch.setenv("JIWOA_PREFETCH", "0")
    pipeline.clear()
    prog = compilation.Program(_double, name="double-off")
    entries = pipeline.stats()["entries"]
    pipeline.prefetch(prog, 0, np.zeros(2, np.float32))
    assert pipeline.stats()["entries"] == entries


def test_cancel_drops_queued_programs_and_waits_for_the_running_one(ahead):
    progs = [compilation.Program(_slow, name=f"slow{i}") for i in range(4)]
    x = np.eye(6, dtype=np.float32)
    for p in progs:
        pipeline.prefetch(p, 1, x)
    dropped = pipeline.cancel()
    assert 0 <= dropped <= len(progs)
    worker = [t for t in threading.enumerate() if t.name == "jiwoa-compile-ahead"]
    assert len(worker) == 1
    # nothing is running or queued now: a compile of a dropped program compiles it here
    states = {e.state for e in pipeline._entries.values()}
    assert states <= {"done"}
    compiled, info = pipeline.compile(progs[-1], 1, x)
    assert info.source != "shared"
    np.testing.assert_allclose(np.asarray(compiled(x)), np.asarray(jax.jit(_slow)(x)),
                               rtol=1e-6)


def test_a_failed_study_cancels_what_it_queued(ahead, tmp_path, monkeypatch):
    from jiwoa.experiments import bench
    from jiwoa.experiments.config import ExperimentConfig
    from jiwoa.experiments.study import Arm

    config = ExperimentConfig(name="t", arms=(Arm("IWOA", "iwoa"), Arm("PSO", "pso")),
                              functions=("F1", "F2"), dtype="float32", num_trials=2,
                              num_steps=4, population_size=6, compile="fast")

    def boom(self):
        raise RuntimeError("interrupted")

    monkeypatch.setattr("jiwoa.experiments.study.ArmJob.run", boom)
    calls = []
    real = pipeline.cancel
    monkeypatch.setattr(pipeline, "cancel", lambda: calls.append(1) or real())
    with pytest.raises(RuntimeError, match="interrupted"):
        bench.run_experiment(config, tmp_path)
    assert calls and {e.state for e in pipeline._entries.values()} <= {"done"}
