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
    shifted = problems.SHIFTED_FUNCTIONS + problems.ROTATED_FUNCTIONS
    every = study.layout_for(table42, shifted)          # jiwoa reproduce: one layout for all
    assert [(f.num_dims, f.slots) for f in every] == [(30, 6), (2, 1), (3, 1), (4, 1)]
    assert every[0].members == problems.family_members(30) and len(every[0].members) == 18
    assert study.family_calls(table42, every) == [(("F1", "F2", "F3", "F4", "F5", "F6"),
                                                   ("F7",), ("F8",), ("F9",))]
    assert study.family_calls(shifted, every) == [(problems.SHIFTED_FUNCTIONS, (), (), ()),
                                                  (problems.ROTATED_FUNCTIONS, (), (), ())]
    assert len(study.family_calls(table42 + shifted, every)) == 3
    assert study.family_calls(("F8", "F2r"), every) == [(("F2r",), (), ("F8",), ())]
    # alone, a study's layout holds its own functions only
    assert study.family_calls(table42) == study.family_calls(table42, every)
    assert study.family_calls(shifted) == [(problems.SHIFTED_FUNCTIONS,),
                                           (problems.ROTATED_FUNCTIONS,)]
    assert study.family_calls(("F8", "F2r")) == [(("F2r",), ("F8",))]
    assert study.layout_for(("F1",)) == (study.Family(30, 1, ("F1",)),)
    with pytest.raises(ValueError, match="not in the layout"):
        study.family_calls(("F1", "F7"), study.layout_for(("F1",)))
    with pytest.raises(ValueError, match="at least one problem"):
        study.layout_for(())


def test_stack_slots_and_padding():
    st = problems.stack(("F3s", "F5r"), slots=6)
    assert st.lower.shape == (6, 30) and st.name == "family_30d"
    np.testing.assert_array_equal(st.data.active, [True, True] + [False] * 4)
    every = problems.family_members(30)
    np.testing.assert_array_equal(st.data.index[:2], [every.index("F3s"), every.index("F5r")])
    np.testing.assert_array_equal(st.data.variant[:2], [1, 2])
    assert problems.stack((), 1, num_dims=2).data.active.tolist() == [False]
    # one fitness object per dimension and members: every such stack of a shape is the same
    # pytree structure
    assert problems.stack(("F1",), 6).fitness is problems.stack(("F2r",), 6).fitness
    few = problems.stack(("F5r",), 2, members=("F5r", "F3s"))
    assert few.data.index[0] == 1 and few.fitness is problems.family_fitness(30, ("F3s", "F5r"))
    assert few.fitness is not st.fitness
    with pytest.raises(ValueError, match="one dimension"):
        problems.stack(("F1", "F7"))
    with pytest.raises(ValueError, match="slots must be"):
        problems.stack(("F1", "F2"), slots=1)
    with pytest.raises(ValueError, match="members must hold"):
        problems.stack(("F1", "F2"), members=("F1",))
    with pytest.raises(ValueError, match="non-empty subset"):
        problems.stack(("F1",), members=("F1", "F7"))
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
    padded = (True,) * len(stacks)
    outs = study.run_problems_program(compilation.FAST_LEVEL, optimizer, padded, keys, stacks,
                                      params)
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
    layout = study.layout_for(names)
    stacks = study.family_stacks(study.family_calls(names, layout)[0], np.float32, layout)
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
    sets = [("F2", "F7"), ("F2s", "F7"), ("F1r", "F3", "F5s", "F7")]
    layout = study.layout_for(*sets)     # as jiwoa reproduce lays out its studies
    first = study.run_arm(study.Arm("IWOA", "iwoa"), sets[0], layout=layout, shared=True, **kw)
    before = compilation.compile_count()
    for arm in (study.Arm("fixed", "iwoa", {"weight": "fixed"}),
                study.Arm("linear", "iwoa", {"weight": "linear"})):
        for names in sets[1:]:          # other functions, the same shapes and layout
            study.run_arm(arm, names, layout=layout, shared=True, **kw)
    assert compilation.compile_count() == before
    # the numbers depend on neither the layout nor the shared form: alone (its own program,
    # without padding, the static IWOA) the same bits
    alone = study.run_arm(study.Arm("IWOA", "iwoa"), sets[0], **kw)
    for a, b in zip(first, alone):
        np.testing.assert_array_equal(a.final, b.final)
        np.testing.assert_array_equal(a.curves, b.curves)


def test_padding_slots_run_nothing_and_cells_are_those_of_lone_runs():
    kw = dict(num_trials=TRIALS, num_steps=STEPS, population_size=POP, seed=2, compile="fast")
    cells = study.run_arm(study.Arm("PSO", "pso"), ("F9", "F2s"), **kw)
    assert [c.problem for c in cells] == ["F9", "F2s"]
    optimizer, params = algorithms.get("pso").build(POP, STEPS)
    params = study.validated_params(optimizer, ("F9",), params, None)
    layout = study.layout_for(("F9", "F2s"))
    stacks = study.family_stacks(study.family_calls(("F9",), layout)[0], np.float32, layout)
    finals, curves = _final(optimizer, params, stacks)
    assert len(finals) == 2 and np.all(finals[0] == 0)     # the empty 30-D family: zeros
    lone = core.run_batch_program(compilation.FAST_LEVEL, optimizer, sharded_trial_keys(2, TRIALS),
                                  core.prepare(optimizer, problems.get("F9"), params)[0], params)
    np.testing.assert_allclose(cells[0].final, np.asarray(lone[0].best_fitness), rtol=1e-5)
