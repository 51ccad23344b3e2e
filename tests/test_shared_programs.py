"""Programs keyed by shape, not by content: the family stacks of the benchmark functions and the
whale variants as data give the numbers of the programs they replace, bit for bit, and one
program serves every study of the same shapes."""

import jax
import numpy as np
import pytest

from jiwoa import algorithms, compilation, core, pipeline, problems
from jiwoa.experiments import study
from jiwoa.keys import sharded_trial_keys

POP, STEPS, TRIALS = 10, 40, 3


def test_family_calls_lay_out_the_shipped_studies():
    table42 = problems.names(shifted=False)
    assert study.family_calls(table42) == [(("F1", "F2", "F3", "F4", "F5", "F6"), ("F7",),
                                            ("F8",), ("F9",))]
    shifted = problems.SHIFTED_FUNCTIONS + problems.ROTATED_FUNCTIONS
    assert study.family_calls(shifted) == [(problems.SHIFTED_FUNCTIONS, (), (), ()),
                                           (problems.ROTATED_FUNCTIONS, (), (), ())]
    assert len(study.family_calls(table42 + shifted)) == 3
    assert study.family_calls(("F8", "F2r")) == [(("F2r",), (), ("F8",), ())]


def test_stack_slots_and_padding():
    st = problems.stack(("F3s", "F5r"), slots=6)
    assert st.lower.shape == (6, 30) and st.name == "family_30d"
    np.testing.assert_array_equal(st.data.active, [True, True] + [False] * 4)
    np.testing.assert_array_equal(st.data.index[:2], [2, 4])
    np.testing.assert_array_equal(st.data.variant[:2], [1, 2])
    assert problems.stack((), 1, num_dims=2).data.active.tolist() == [False]
    # one fitness object per dimension: every stack of a shape is the same pytree structure
    assert problems.stack(("F1",), 6).fitness is problems.stack(("F2r",), 6).fitness
    with pytest.raises(ValueError, match="one dimension"):
        problems.stack(("F1", "F7"))
    with pytest.raises(ValueError, match="slots must be"):
        problems.stack(("F1", "F2"), slots=1)
    with pytest.raises(ValueError, match="no built-in function has 5 dimensions"):
        problems.family_fitness(5)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_family_slots_evaluate_each_function(dtype):
    """The centre and shifted slots compute their function's operations on the same numbers:
    the same bits. A rotated slot multiplies by Q as an argument where the closure folds it
    in as a constant, and XLA may then sum the product in another order: equal to rounding
    here (the studies' rotated cells are bit for bit the same, benchmarks/RESULTS.md)."""
    names = ("F1", "F3s", "F4r", "F6s", "F2r", "F5")
    with jax.enable_x64(dtype == np.float64):
        st = problems.stack(names).with_dtype(dtype)
        x = np.random.default_rng(3).uniform(-4.0, 4.0, (7, 30)).astype(dtype)

        def family_values(stack, x):
            return jax.lax.map(lambda p: p.evaluate(x), stack)

        got = np.asarray(jax.jit(family_values)(st, x))
        for i, name in enumerate(names):
            alone = problems.get(name).with_dtype(dtype)
            want = np.asarray(jax.jit(lambda p, x: p.evaluate(x))(alone, x))
            if name.endswith("r"):
                np.testing.assert_allclose(got[i], want, rtol=8 * np.finfo(dtype).eps,
                                           err_msg=name)
            else:
                np.testing.assert_array_equal(got[i], want, err_msg=name)


def _final(optimizer, params, stacks):
    keys = sharded_trial_keys(4, TRIALS)
    outs = study.run_problems_program(compilation.FAST_LEVEL, optimizer, keys, stacks, params)
    return [np.asarray(o[0].best_fitness) for o in outs], [np.asarray(o[1].curve) for o in outs]


@pytest.mark.parametrize("name,options", [
    ("woa", {}), ("iwoa", {}), ("iwoa", {"weight": "fixed"}), ("iwoa", {"weight": "linear"}),
    ("iwoa", {"init": "uniform", "convergence": "linear"}), ("iwoa", {"coefficient": "random"}),
    ("iwoa", {"init": "uniform"}), ("iwoa", {"convergence": "linear"}),
    ("iwoa", {"init": "uniform", "coefficient": "random", "convergence": "linear"}),
    ("woa", {"spiral": "mirjalili"}),
])
def test_whale_variants_as_data_give_their_static_numbers(name, options):
    spec = algorithms.get(name)
    optimizer, params = spec.build(POP, STEPS, diagnostics=False, **options)
    names = ("F1", "F4s", "F8")
    params = study.validated_params(optimizer, names, params, np.float32)
    stacks = study.family_stacks(study.family_calls(names)[0], np.float32)
    shared, shared_params = spec.shared_form(optimizer, params)
    assert shared.name == "whale" and shared.config.weight == "data"
    static = _final(optimizer, params, stacks)
    data = _final(shared, shared_params, stacks)
    for a, b in zip(static[0] + static[1], data[0] + data[1]):
        np.testing.assert_array_equal(a, b)


def test_shared_form_leaves_the_vector_reading_and_other_algorithms_alone():
    spec = algorithms.get("woa")
    optimizer, params = spec.build(POP, STEPS, coefficients="vector")
    assert spec.shared_form(optimizer, params) == (optimizer, params)
    pso = algorithms.get("pso")
    optimizer, params = pso.build(POP, STEPS)
    assert pso.shared_form(optimizer, params) == (optimizer, params)
    iwoa = algorithms.get("iwoa")
    forms = [iwoa.shared_form(*iwoa.build(POP, STEPS, **o))[0]
             for o in ({}, {"weight": "fixed"}, {"weight": "linear"}, {"init": "uniform"},
                       {"coefficient": "random"})]
    assert all(f == forms[0] and hash(f) == hash(forms[0]) for f in forms)  # one program
    woa = spec.shared_form(*spec.build(POP, STEPS))[0]
    assert woa != forms[0]   # the convergence factor stays static (shared_form's docstring)


def test_one_program_serves_every_variant_and_function_of_a_shape():
    pipeline.clear()
    kw = dict(num_trials=TRIALS, num_steps=STEPS, population_size=POP, seed=1,
              compile="fast")
    study.run_arm(study.Arm("IWOA", "iwoa"), ("F2", "F7"), **kw)
    before = compilation.compile_count()
    for arm in (study.Arm("fixed", "iwoa", {"weight": "fixed"}),
                study.Arm("linear", "iwoa", {"weight": "linear"})):
        study.run_arm(arm, ("F2s", "F7"), **kw)            # another function, the same shapes
        study.run_arm(arm, ("F1r", "F3", "F5s", "F7"), **kw)
    assert compilation.compile_count() == before


def test_padding_slots_run_nothing_and_cells_are_those_of_lone_runs():
    kw = dict(num_trials=TRIALS, num_steps=STEPS, population_size=POP, seed=2, compile="fast")
    cells = study.run_arm(study.Arm("PSO", "pso"), ("F9", "F2s"), **kw)
    assert [c.problem for c in cells] == ["F9", "F2s"]
    optimizer, params = algorithms.get("pso").build(POP, STEPS)
    params = study.validated_params(optimizer, ("F9",), params, None)
    stacks = study.family_stacks(study.family_calls(("F9",))[0], np.float32)
    finals, curves = _final(optimizer, params, stacks)
    assert all(np.all(f == 0) for f in finals[:3])          # the empty families: zeros
    lone = core.run_batch_program(compilation.FAST_LEVEL, optimizer, sharded_trial_keys(2, TRIALS),
                                  core.prepare(optimizer, problems.get("F9"), params)[0], params)
    np.testing.assert_allclose(cells[0].final, np.asarray(lone[0].best_fitness), rtol=1e-5)
