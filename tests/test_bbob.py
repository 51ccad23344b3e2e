"""jiwoa.problems.bbob against COCO's own implementation (``cocoex``, a test dependency only).

For every function f1-f24, instances 1-15 and D = 2, 5, 10, 20: the values at 8 random points
(6 in COCO's region of interest [-5, 5]^D, 2 in [-7, 7]^D, where the penalties f_pen and f5's
boundary handling act) and at x_opt, in float64, equal ``cocoex``'s to a relative ``RTOL``; x_opt
equals COCO's best parameter (as far as cocoex prints it: 16 decimals) and lies in [-4, 4]^D
(f5: |x_opt_i| = 5); f(x_opt) = f_opt. The suite is ``cocoex.Suite("bbob", "instances: 1-15",
...)``: the suite's default instances (``""``) are COCO's current ones, 1-5 and 101-110.

Tolerances. The instance data repeat COCO's arithmetic operation for operation (x_opt and
f_opt agree to every digit cocoex gives); what differs is the evaluation: XLA sums
matrix-vector products and reductions in its own order and its CPU backend fuses ``a * b + c``
into one multiply-add (cocoex's C rounds the product first), so z differs from COCO's in the
last bit or two. Most functions then agree to 1e-14 relative (the worst: 2.5e-13 for f18,
1.4e-12 for f22, 1.0e-12 for f23), held to ``RTOL_DEFAULT`` = 1e-11. Two functions amplify z's
last bit and are held to 1e-9: f16 Weierstrass (cos of 2 pi 3^k (z + 1/2) up to k = 11,
arguments near 1e6 whose error is 1e6 times z's, then cubed; measured 1.0e-10) and f19
Griewank-Rosenbrock (cos s_i with s_i = 100 (z_i^2 - z_{i+1})^2 + ... up to 1e5 in the box and
more at the points outside it; measured 4.2e-10).

Each (function, dimension) is one jitted batched function called with all 15 instances: the test
counts its traces (one) as the check that the instance is data, not part of the program.
"""

from __future__ import annotations

import collections
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa.problems import bbob

cocoex = pytest.importorskip("cocoex")

FIDS = tuple(range(1, 25))
IIDS = tuple(range(1, 16))
DIMS = (2, 5, 10, 20)
RTOL_DEFAULT = 1e-11
RTOL = {16: 1e-9, 19: 1e-9}
N_INSIDE, N_OUTSIDE = 6, 2

TRACES: collections.Counter = collections.Counter()


def _counted(fid: int):
    def run(xs, inst):
        TRACES[(fid, xs.shape, str(xs.dtype))] += 1   # runs once per trace, not per call
        return bbob.evaluate_batch(fid, xs, inst)
    return jax.jit(run)


# one jitted batched function per function: one program per (dimension, batch size, dtype)
EVAL = {fid: _counted(fid) for fid in FIDS}


@pytest.fixture(scope="module")
def suite():
    s = cocoex.Suite("bbob", "instances: 1-15", "dimensions: " + ",".join(map(str, DIMS)))
    yield s
    s.free()


def _points(fid: int, dim: int) -> np.ndarray:
    rng = np.random.default_rng(1000 * fid + dim)
    return np.vstack([rng.uniform(-5.0, 5.0, (N_INSIDE, dim)),
                      rng.uniform(-7.0, 7.0, (N_OUTSIDE, dim))])


def _coco_best_parameter(problem, folder) -> np.ndarray:
    """COCO's x_opt: cocoex writes it (16 decimals) to a file in the working directory."""
    old = os.getcwd()
    os.chdir(folder)
    try:
        problem._best_parameter("print")
        return np.atleast_1d(np.loadtxt("._bbob_problem_best_parameter.txt"))
    finally:
        os.chdir(old)


def compare(suite, fid: int, dim: int, folder) -> dict:
    """Evaluate f_fid, instances IIDS, in ``dim`` dimensions with jiwoa and cocoex; return the
    worst relative value error, the worst x_opt difference and jiwoa's and cocoex's values."""
    base = _points(fid, dim)
    worst = {"rel": 0.0, "x_opt": 0.0, "f_opt": 0.0}
    mine_all, ref_all = [], []
    with jax.enable_x64(True):
        for iid in IIDS:
            inst = bbob.instance(fid, iid, dim)
            xs = np.vstack([base, inst.x_opt])
            mine = np.asarray(EVAL[fid](jnp.asarray(xs), inst))
            problem = suite.get_problem_by_function_dimension_instance(fid, dim, iid)
            try:
                ref = np.array([problem(x) for x in xs])
                x_coco = _coco_best_parameter(problem, folder)
            finally:
                problem.free()
            worst["rel"] = max(worst["rel"], float(np.max(np.abs(mine - ref) / np.abs(ref))))
            worst["x_opt"] = max(worst["x_opt"], float(np.max(np.abs(x_coco - inst.x_opt))))
            worst["f_opt"] = max(worst["f_opt"],
                                 abs(float(mine[-1]) - float(inst.f_opt)) / abs(float(inst.f_opt)))
            mine_all.append(mine)
            ref_all.append(ref)
    worst["mine"], worst["ref"] = np.array(mine_all), np.array(ref_all)
    return worst


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("fid", FIDS)
def test_matches_cocoex(suite, fid, dim, tmp_path):
    result = compare(suite, fid, dim, tmp_path)
    np.testing.assert_allclose(result["mine"], result["ref"], rtol=RTOL.get(fid, RTOL_DEFAULT),
                               atol=0.0, err_msg=f"f{fid} D={dim}")
    assert result["x_opt"] <= 1e-16, f"x_opt differs from COCO's by {result['x_opt']}"
    assert result["f_opt"] <= 1e-14, f"f(x_opt) differs from f_opt by {result['f_opt']} (rel.)"
    # one trace (one program) served all 15 instances
    assert TRACES[(fid, (N_INSIDE + N_OUTSIDE + 1, dim), "float64")] == 1


@pytest.mark.parametrize("fid", FIDS)
def test_optimum_in_box(fid):
    for dim in DIMS:
        for iid in IIDS:
            x = bbob.instance(fid, iid, dim).x_opt
            if fid == 5:
                assert np.all(np.abs(x) == 5.0)
            else:
                assert np.all(np.abs(x) <= 4.0), (fid, dim, iid)


def test_instances_are_data():
    # stacked instances, vmapped: the same values as one call per instance
    fid, dim = 21, 5
    insts = [bbob.instance(fid, iid, dim) for iid in IIDS]
    xs = np.stack([_points(fid, dim)] * len(IIDS))
    with jax.enable_x64(True):
        stacked = jax.jit(jax.vmap(lambda x, i: bbob.evaluate_batch(fid, x, i)))(
            jnp.asarray(xs), bbob.stack_instances(insts))
        single = np.stack([np.asarray(bbob.batch_evaluator(fid)(jnp.asarray(xs[0]), i))
                           for i in insts])
    np.testing.assert_allclose(np.asarray(stacked), single, rtol=1e-13)
    # every instance's Problem has one pytree structure and one set of leaf shapes: one program
    problems = [bbob.problem(fid, iid, dim) for iid in IIDS]
    assert len({jax.tree_util.tree_structure(p) for p in problems}) == 1
    assert len({tuple(np.shape(leaf) for leaf in jax.tree_util.tree_leaves(p))
                for p in problems}) == 1
    traces = []

    def run(p, x):
        traces.append(1)
        return p.evaluate(x)

    step = jax.jit(run)
    x = jnp.asarray(_points(fid, dim), jnp.float32)
    values = [np.asarray(step(p.with_dtype(jnp.float32), x)) for p in problems]
    assert len(traces) == 1
    assert all(v.dtype == np.float32 and np.all(np.isfinite(v)) for v in values)


@pytest.mark.parametrize("fid", FIDS)
def test_float32(fid):
    dim = 10
    for iid in (1, 2):
        inst32 = bbob.instance(fid, iid, dim, np.float32)
        xs = np.vstack([_points(fid, dim), inst32.x_opt]).astype(np.float32)
        v32 = np.asarray(bbob.batch_evaluator(fid)(jnp.asarray(xs), inst32))
        assert v32.dtype == np.float32 and np.all(np.isfinite(v32))
        f_opt = float(inst32.f_opt)
        assert abs(float(v32[-1]) - f_opt) <= 1e-6 * max(1.0, abs(f_opt))
        with jax.enable_x64(True):
            v64 = np.asarray(EVAL[fid](jnp.asarray(xs, jnp.float64), bbob.instance(fid, iid, dim)))
        # float32 rounding of z, amplified as in the docstring (f19: cos of s ~ 1e5): 1e-2
        scale = np.maximum(1.0, np.abs(v64))
        assert np.all(np.abs(v32[:-1] - v64[:-1]) <= 1e-2 * scale[:-1])


def test_bad_input():
    for bad in (0, 25, 1.0, True, "1"):
        with pytest.raises(ValueError, match="fid"):
            bbob.instance(bad, 1, 2)
    with pytest.raises(ValueError, match="iid"):
        bbob.instance(1, 0, 2)
    with pytest.raises(ValueError, match="iid"):
        bbob.problem(1, bbob.MAX_INSTANCE + 1, 2)
    with pytest.raises(ValueError, match="dim"):
        bbob.problem(1, 1, 1)
    with pytest.raises(ValueError, match="dtype"):
        bbob.instance(1, 1, 2, dtype=np.int32)
    with pytest.raises(ValueError, match="lower"):
        bbob.problem(1, 1, 2, lower=5.0, upper=-5.0)
    inst = bbob.instance(3, 1, 5)
    with pytest.raises(ValueError, match="dimension"):
        bbob.evaluate(3, np.zeros(4), inst)
    with pytest.raises(ValueError, match="shape"):
        bbob.evaluate(3, np.zeros((2, 5)), inst)
    with pytest.raises(ValueError, match="fid"):
        bbob.evaluate(0, np.zeros(5), inst)


def test_module_tables():
    assert sorted(bbob.FUNCTIONS) == list(FIDS)
    assert sorted(f for group in bbob.GROUPS.values() for f in group) == list(FIDS)
    p = bbob.problem(7, 3, 5)
    assert p.name == "bbob_f007_d05" and p.num_dims == 5 and p.optimum is None
    assert float(p.data.f_opt) == float(bbob.instance(7, 3, 5).f_opt)
