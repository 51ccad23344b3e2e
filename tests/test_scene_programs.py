"""One compiled program for every scene of the same array sizes (``jiwoa.uav.scene``'s slot
buckets, the ground kind and the altitude reference as data).

A padded scene (``bucket_scene``) gives the unpadded scene's cost terms bit for bit; the
``has_terrain`` and ``agl`` flags, read by ``lax.cond`` inside the program, give the terms of
the same cost with the branch chosen in Python (the static path the flags replaced) bit for
bit (AGL terms: to float32 rounding, see the test), and stay real conditionals under ``vmap``; two 3-D scene kinds run ONE compiled planner,
and one tasks program (``compile_count``: the second compiles nothing). Small fixed shapes.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.extend.core as jex_core
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jiwoa import compilation
from jiwoa.uav import planning
from jiwoa.uav.path import CostParams, PathConfig, PathTerms, decision_bounds, evaluate
from jiwoa.uav.scene import (SLOT_MINIMUM, SceneError, bucket_scene, bucket_slots, data_flags,
                             pad_scene, parse_scene, scene_to_dict, static_flags)

CFG = PathConfig(num_waypoints=4, num_samples=32)
PARAMS = CostParams()
BATCH = 8
TERRAIN = dict(a=0.5, b=0.8, c=0.6, d=0.9, e=0.4, f=0.7, g=0.3, scale=2.0, amplitude=1.5,
               base=0.0, peaks=[dict(center=[0, 0], height=8.0, spread=[3.0, 2.0]),
                                dict(center=[-4, 5], height=6.0, spread=[2.0, 2.5])])
TABLES = {
    "2d": dict(kind="2d", lower=[0, 0], upper=[20, 20], start=[1, 1], goal=[19, 19],
               safety_radius=0.5,
               obstacles=[dict(shape="circle", center=[5, 14], radius=2.0),
                          dict(shape="circle", center=[14, 5], radius=2.0)]),
    "3d": dict(kind="3d", lower=[0, 0, 0], upper=[20, 20, 20], start=[1, 1, 5],
               goal=[19, 19, 15], safety_radius=0.5, altitude=[2, 18],
               obstacles=[dict(shape="sphere", center=[10, 10, 12], radius=3.0),
                          dict(shape="cylinder", center=[14, 6], radius=1.0, height=8.0)]),
    "terrain": dict(kind="terrain", lower=[-10, -10, -10], upper=[10, 10, 30],
                    start=[-9, -9, 18], goal=[9, 9, 18], safety_radius=0.5, altitude=[5, 25],
                    terrain=TERRAIN,
                    obstacles=[dict(shape="sphere", center=[3, -3, 14], radius=2.0)]),
    "warehouse": dict(kind="warehouse", lower=[0, 0, 0], upper=[30, 20, 8], start=[1, 1, 6],
                      goal=[29, 19, 7], safety_radius=0.3, altitude=[0.5, 7.5],
                      warehouse=dict(rows=3, columns_per_row=5, spacing=4.0, aisle=5.0,
                                     radius=0.5, height=5.0)),
}
# the band above the ground: over the terrain, and over the floor of a 3d box
TABLES["terrain_agl"] = dict(TABLES["terrain"], altitude_reference="agl", altitude=[4.0, 30.0])
TABLES["3d_agl"] = dict(TABLES["3d"], altitude_reference="agl", altitude=[2.0, 18.0])
SCENES = {k: parse_scene(t) for k, t in TABLES.items()}
KINDS_3D = ("3d", "terrain", "warehouse", "terrain_agl", "3d_agl")


@functools.partial(jax.jit, static_argnums=2)
def eval_batch(X, scene, config):
    """Every term of every row; the scene is an argument (its flags and masks: data)."""
    return jax.vmap(lambda x: evaluate(x, scene, PARAMS, config))(X)


def decisions(scene, seed):
    lo, hi = decision_bounds(scene, CFG)
    u = np.random.default_rng(seed).uniform(size=(BATCH, lo.size))
    scale = np.array([0.05, 0.3, 1.0, 1.5])[np.arange(BATCH) % 4][:, None]  # near .. far out
    return jnp.asarray((lo + u * (hi - lo)) * scale, jnp.float32)


def assert_same_bits(a: PathTerms, b: PathTerms, what):
    for name in PathTerms._fields:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f"{what}: {name} {x} != {y}"


# ----------------------------------------------------------------------------- slot buckets

def test_bucket_rule_and_shared_shapes():
    assert [bucket_slots(n, 16) for n in (0, 1, 15, 16, 17, 40, 64, 65)] == [
        16, 16, 16, 16, 32, 64, 64, 128]
    assert SLOT_MINIMUM == {"spheres": 16, "cylinders": 64, "peaks": 8}
    shapes = {}
    for kind in ("3d", "terrain", "warehouse", "terrain_agl"):
        b = bucket_scene(SCENES[kind])
        assert (b.kind, b.name) == (SCENES[kind].kind, SCENES[kind].name)   # labels kept
        assert (b.spheres.shape, b.cylinders.shape, b.terrain.peaks.shape) == (
            (16, 4), (64, 5), (8, 5))
        assert int(b.sphere_mask.sum()) == int(SCENES[kind].sphere_mask.sum())
        assert int(b.cylinder_mask.sum()) == int(SCENES[kind].cylinder_mask.sum())
        shapes[kind] = jax.tree_util.tree_structure(b), [
            v.shape for v in jax.tree_util.tree_leaves(b)]
    assert len({str(s) for s in shapes.values()}) == 1
    flat = bucket_scene(SCENES["2d"])
    assert flat.spheres.shape == (0, 4) and flat.cylinders.shape == (64, 5)  # 2-D: no spheres
    # the resolved scene (plan.json) is the same with or without the padding
    assert scene_to_dict(bucket_scene(SCENES["terrain"])) == scene_to_dict(SCENES["terrain"])
    # a list longer than its minimum takes the next power of two
    more = pad_scene(SCENES["3d"], spheres=17)
    assert bucket_scene(more).spheres.shape == (32, 4)


@pytest.mark.parametrize("kind", ["2d", *KINDS_3D])
@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=3)
def test_padded_scene_gives_the_same_terms_bit_for_bit(kind, seed):
    scene = SCENES[kind]
    X = decisions(scene, seed)
    assert_same_bits(eval_batch(X, bucket_scene(scene), CFG), eval_batch(X, scene, CFG),
                     f"{kind} padded")


# ----------------------------------------------------------------------------- flags as data

def static_eval(X, scene):
    """:func:`eval_batch` with the ground and reference branches chosen in Python, as the code
    did before the flags were data: the scene is still an argument (its arrays data, as in
    ``eval_batch``), but a ``lax.cond`` on its ``has_terrain`` or ``agl`` tracer calls the
    branch the flag's value picks; every other cond (the slot blocks) stays."""
    values = {}
    real = jax.lax.cond

    def cond(pred, true_fun, false_fun, *operands):
        if id(pred) in values:
            return (true_fun if values[id(pred)] else false_fun)(*operands)
        return real(pred, true_fun, false_fun, *operands)

    def run(X, s):
        values.clear()
        values[id(s.has_terrain)] = bool(scene.has_terrain)
        values[id(s.agl)] = bool(scene.agl)
        return jax.vmap(lambda x: evaluate(x, s, PARAMS, CFG))(X)

    jax.lax.cond = cond
    try:
        return jax.jit(run)(X, scene)
    finally:
        jax.lax.cond = real


@pytest.mark.parametrize("kind", KINDS_3D)
def test_data_selected_ground_and_reference_equal_the_static_path(kind):
    """Bit for bit where the altitude reference is AMSL (the path's AMSL terms are the static
    expressions themselves). The AGL terms come from a ``lax.cond`` (not computed for AMSL
    scenes), and XLA may fuse the band's sum inside it otherwise than in the static program:
    on an AVX-512 CPU one sample of terrain_agl's band differs by one float32 ulp. There the
    terms agree to float32 rounding."""
    scene = bucket_scene(SCENES[kind])
    X = decisions(scene, 11)
    got, want = eval_batch(X, scene, CFG), static_eval(X, scene)
    if not SCENES[kind].agl:
        assert_same_bits(got, want, f"{kind} data vs static")
        return
    for name in PathTerms._fields:
        x, y = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert x.dtype == y.dtype
        np.testing.assert_allclose(x, y, rtol=4e-7, atol=0, err_msg=f"{kind}: {name}")


def test_flag_conds_stay_conditionals_under_vmap():
    """Under the planners' vmaps the flags and masks are unbatched: every lax.cond of the cost
    (ground, reference, obstacle and peak slots) stays a cond, none becomes a select of both
    branches, and the compiled program holds conditionals."""
    scene = bucket_scene(SCENES["terrain"])
    X = decisions(scene, 0)
    jaxpr = jax.make_jaxpr(lambda X, s: jax.vmap(lambda x: evaluate(x, s, PARAMS, CFG))(X))(
        X, scene)

    def eqns(jx):
        yield from jx.eqns
        for sub in jex_core.subjaxprs(jx):
            yield from eqns(sub)

    conds = [e for e in eqns(jaxpr.jaxpr) if e.primitive.name == "cond"]
    # the sphere, cylinder and two peak slot loops (ground height at the points, slope bound
    # twice), the ground's clearance and the reference's (twice: ground rows) at least
    assert len(conds) >= 6
    assert all(not e.invars[0].aval.shape for e in conds)      # scalar, unbatched predicates
    hlo = jax.jit(lambda X, s: jax.vmap(lambda x: evaluate(x, s, PARAMS, CFG))(X)).lower(
        X, scene).as_text()
    assert "stablehlo.case" in hlo or "stablehlo.if" in hlo


# ----------------------------------------------------------------------------- one planner

SMALL = dict(config=CFG, cost=CostParams(d_min=1.0), population_size=8, num_steps=4,
             num_trials=2, seed=1)


def test_two_3d_scene_kinds_share_one_compiled_planner():
    first = planning.plan("woa", SCENES["3d"], shared=True, **SMALL)
    assert first.terms.cost.shape == (2,)
    shared = {}
    for kind in ("terrain", "warehouse", "terrain_agl"):
        before = compilation.compile_count()
        shared[kind] = res = planning.plan("woa", SCENES[kind], shared=True, **SMALL)
        assert compilation.compile_count() == before, kind    # nothing compiled
        assert np.all(np.isfinite(res.terms.cost)) and res.waypoints.shape == (2, 4, 3)
    # the scene's arrays are what the plans read: another scene, other paths
    assert not np.array_equal(res.waypoints, first.waypoints)
    # a scene's own program (static flags, no padding) plans the same paths, bit for bit
    for kind in ("terrain", "terrain_agl"):
        own = planning.plan("woa", SCENES[kind], **SMALL)
        assert own.waypoints.tobytes() == shared[kind].waypoints.tobytes(), kind
        assert_same_bits(own.terms, shared[kind].terms, kind)


def test_pick_tasks_of_two_3d_scene_kinds_share_one_tasks_program():
    def tasks(scene):   # two valid tasks of the scene: there and back
        a, b = np.asarray(scene.start, float), np.asarray(scene.goal, float)
        return np.stack([a, b]), np.stack([b, a])

    first = planning.plan_tasks("woa", SCENES["warehouse"], *tasks(SCENES["warehouse"]),
                                shared=True, **SMALL)
    before = compilation.compile_count()
    other = planning.plan_tasks("woa", SCENES["terrain"], *tasks(SCENES["terrain"]),
                                shared=True, **SMALL)
    assert compilation.compile_count() == before
    assert first.terms.cost.shape == other.terms.cost.shape == (2, 2)
    assert np.all(np.isfinite(other.terms.cost))


def test_bad_task_is_refused_before_anything_compiles():
    before = compilation.compile_count()
    with pytest.raises(SceneError, match="task 0"):
        planning.plan_tasks("woa", SCENES["warehouse"], [[50.0, 1.0, 6.0]], [[29.0, 19.0, 7.0]],
                            **SMALL)
    with pytest.raises(ValueError, match="num_trials"):
        planning.plan("woa", SCENES["terrain"], **(SMALL | {"num_trials": 0}))
    assert compilation.compile_count() == before


def test_static_flags_leave_the_flags_out_of_the_leaves():
    scene = SCENES["terrain_agl"]
    own, data = static_flags(scene), data_flags(scene)
    assert own.has_terrain is True and own.agl is True
    leaves = jax.tree_util.tree_leaves
    assert len(leaves(data)) == len(leaves(own)) + 2
    back = jax.tree_util.tree_map(lambda x: x, own)      # the flags survive a tree_map
    assert back.has_terrain is True and back.agl is True and back.ndim == own.ndim
    assert jax.tree_util.tree_structure(own) != jax.tree_util.tree_structure(data)
    assert (jax.tree_util.tree_structure(static_flags(SCENES["3d"]))
            != jax.tree_util.tree_structure(static_flags(SCENES["terrain"])))


def test_scene_labels_are_not_part_of_the_program_key():
    a = SCENES["3d"]
    b = dataclasses.replace(a, name="another name", kind="warehouse")
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert a.altitude_reference == "amsl" and SCENES["3d_agl"].altitude_reference == "agl"
    assert not a.has_dem and bool(SCENES["terrain"].has_terrain) and not bool(a.has_terrain)
