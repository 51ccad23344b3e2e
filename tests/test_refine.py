"""Gradient refinement of planned paths (jiwoa.uav.refine): checks, the acceptance rule, and
`plan(refine=...)` never worse and never infeasible where the metaheuristic was feasible.

One tiny scene and PathConfig; four refined programs compile (the ladder with restarts, Adam
with restarts and three candidates, the earlier release's L-BFGS, and a three-trial batch).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa.experiments.plan_config import PlanConfigError, parse_plan
from jiwoa.uav import planning
from jiwoa.uav.path import CostParams, PathConfig, decision_bounds, evaluate
from jiwoa.keys import trial_keys
from jiwoa.uav import refine as refine_mod
from jiwoa.uav.refine import RefineConfig, check_refine, refine_batch, refine_trial
from jiwoa.uav.scene import parse_scene
from tests.helpers import TINY_SCENE_RAW
from tests.reference import refine_np

CFG = PathConfig(num_waypoints=4, num_samples=32)
SCENE_RAW = TINY_SCENE_RAW
SCENE = parse_scene(SCENE_RAW)
COST = CostParams(d_min=1.0)
SMALL = dict(config=CFG, cost=COST, population_size=12, num_steps=15, num_trials=6, seed=3)


@pytest.mark.parametrize("field,value", [("top_k", 0), ("top_k", 65), ("steps", 0),
                                         ("steps", 2.5), ("memory", 0), ("method", "bfgs"),
                                         ("learning_rate", 0.0),
                                         ("learning_rate", float("nan")),
                                         ("linesearch_steps", 0), ("top_k", True),
                                         ("restarts", -1), ("restarts", 257),
                                         ("restart_scale", 0.0), ("restart_scale", 1.5),
                                         ("restart_scale", float("nan"))])
def test_refine_config_is_checked_before_anything_runs(field, value):
    bad = RefineConfig()._replace(**{field: value})
    with pytest.raises(ValueError, match=f"refine.{field}"):
        check_refine(bad)
    with pytest.raises(ValueError, match=f"refine.{field}"):
        planning.plan("iwoa", SCENE, refine=bad, **SMALL)
    with pytest.raises(TypeError, match="RefineConfig"):
        check_refine({"steps": 3})


@pytest.fixture(scope="module")
def plain():
    return planning.plan("iwoa", SCENE, **SMALL)


REFINES = [RefineConfig(steps=10),
           RefineConfig(method="adam", steps=10, learning_rate=0.2, top_k=3, restarts=4),
           RefineConfig(method="lbfgs", steps=10, restarts=0)]     # the earlier release's


@pytest.mark.parametrize("refine", REFINES)
def test_refined_plans_are_never_worse_nor_less_feasible(plain, refine):
    polished = planning.plan("iwoa", SCENE, refine=refine, **SMALL)
    assert plain.refined is None and polished.refined.shape == (6,)
    c0, c1 = np.asarray(plain.terms.cost), np.asarray(polished.terms.cost)
    f0, f1 = np.asarray(plain.terms.feasible), np.asarray(polished.terms.feasible)
    kept = polished.refined
    assert np.all(f1 >= f0)                                  # a feasible plan stays feasible
    assert np.all(f1[kept])                                  # only feasible paths are kept
    assert np.all(((c1 < c0) | ~f0)[kept])                   # and only cheaper ones (or rescues)
    assert np.all((c1 <= c0) | ~f0)                          # never a worse feasible plan
    # where refinement was not kept, the plan is the metaheuristic's, bit for bit
    np.testing.assert_array_equal(polished.waypoints[~kept], plain.waypoints[~kept])
    np.testing.assert_array_equal(c1[~kept], c0[~kept])
    # the curves are the metaheuristic's own
    np.testing.assert_array_equal(polished.curves, plain.curves)
    assert kept.any(), "15 IWOA steps leave room: some trial should be polished"
    assert np.all(np.isfinite(c1))


def test_acceptance_rule_keeps_the_original_unless_feasible_and_cheaper():
    lo, hi = (jnp.asarray(v, jnp.float32) for v in decision_bounds(SCENE, CFG))
    x = jnp.zeros(lo.shape, jnp.float32)                     # the straight line: infeasible
    cost = CostParams(*(jnp.asarray(v, jnp.float32) for v in COST))
    terms = evaluate(x, SCENE, cost, CFG)
    assert not bool(terms.feasible)
    pop = jnp.stack([x, x + 0.1])
    fit = jnp.asarray([float(terms.cost), float(terms.cost) + 1.0])
    ref = RefineConfig(method="adam", steps=40, learning_rate=0.3)
    run = jax.jit(lambda b, t: refine_trial(b, t, pop, fit, lo, hi, SCENE, cost, CFG, ref))
    chosen, chosen_terms, better = run(x, terms)
    if bool(better):                                         # feasible and accepted
        assert bool(chosen_terms.feasible)
        assert bool(jnp.all(chosen >= lo)) and bool(jnp.all(chosen <= hi))
    else:
        np.testing.assert_array_equal(chosen, x)
    # a best-so-far that nothing can beat (feasible, cost -inf) is always kept
    unbeatable = terms._replace(feasible=jnp.asarray(True), cost=jnp.asarray(-jnp.inf))
    chosen, chosen_terms, better = run(x, unbeatable)
    assert not bool(better)
    np.testing.assert_array_equal(chosen, x)
    assert float(chosen_terms.cost) == -np.inf


def test_plan_files_take_a_refine_table():
    base = {"name": "r", "algorithms": ["iwoa"], "scene": SCENE_RAW}
    study = parse_plan(dict(base, refine={"steps": 5, "method": "adam"}))
    assert study.refine == RefineConfig(steps=5, method="adam")
    assert "refine" not in parse_plan(base).resolved()       # old studies: old fingerprint
    assert parse_plan(base).fingerprint() != study.fingerprint()
    with pytest.raises(PlanConfigError, match="unknown key 'stepz' in \\[refine\\]"):
        parse_plan(dict(base, refine={"stepz": 5}))
    with pytest.raises(PlanConfigError, match="refine.top_k"):
        parse_plan(dict(base, refine={"top_k": 0}))
    with pytest.raises(PlanConfigError, match="'refine' must be a table"):
        parse_plan(dict(base, refine=3))


def test_ladder_matches_the_numpy_oracle():
    """The ladder iterations (two-loop L-BFGS, fixed line search, clipping to the unit box,
    memory dropped on a rejected step) against tests/reference/refine_np.py, float64: a
    curved valley whose minimum lies outside the box on one axis (clipping active)."""
    a = np.array([0.3, 0.8, 1.4, 0.5])
    c = np.array([1.0, 4.0, 2.0, 9.0])

    def loss_np(u):
        return float(np.sum(c * (u - a) ** 2) + 3.0 * (u[0] * u[1] - 0.2) ** 2 + np.sum(u) ** 4)

    def grad_np(u):
        g = 2 * c * (u - a) + 4 * np.sum(u) ** 3
        w = 6.0 * (u[0] * u[1] - 0.2)
        g[0] += w * u[1]
        g[1] += w * u[0]
        return g

    with jax.enable_x64(True):
        def loss(u):
            return (jnp.sum(c * (u - a) ** 2) + 3.0 * (u[0] * u[1] - 0.2) ** 2
                    + jnp.sum(u) ** 4)

        for steps, memory, rungs in ((1, 3, 8), (6, 3, 8), (25, 2, 5)):
            ref = RefineConfig(steps=steps, memory=memory, linesearch_steps=rungs)
            u0 = np.array([0.9, 0.1, 0.2, 0.7])
            got = np.asarray(jax.jit(lambda u: refine_mod._ladder(loss, u, ref))(u0))
            want = refine_np.ladder(loss_np, grad_np, u0, steps, memory, rungs,
                                    refine_mod.FIRST_STEP)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
            assert np.all((got >= 0) & (got <= 1))
            assert loss_np(got) <= loss_np(u0)


GAP_RAW = {"kind": "2d", "lower": [0.0, 0.0], "upper": [20.0, 20.0], "start": [1.0, 10.0],
           "goal": [19.0, 10.0], "safety_radius": 0.5,
           "obstacles": [{"shape": "circle", "center": [10.0, 6.9], "radius": 2.8},
                         {"shape": "circle", "center": [10.0, 13.1], "radius": 2.8},
                         {"shape": "circle", "center": [18.0, 2.0], "radius": 0.5}]}
# (three circles like SCENE: the same shapes, so its plan programs serve both)


def test_restarts_rescue_a_path_stuck_in_a_gap_too_narrow():
    """The straight line through a gap narrower than twice the safety radius is a local
    minimum of the collision penalty: descents from it stay there (nothing accepted); restarts
    find a path around the pair. Every trial starts from the same stuck line with its own key
    and is rescued by its own restarts."""
    scene = parse_scene(GAP_RAW)
    lo, hi = (jnp.asarray(v, jnp.float32) for v in decision_bounds(scene, CFG))
    cost = CostParams(*(jnp.asarray(v, jnp.float32) for v in COST))
    n, d = 3, lo.shape[0]
    x = jnp.zeros((n, d), jnp.float32)
    terms = jax.vmap(lambda b: evaluate(b, scene, cost, CFG))(x)
    assert not np.asarray(terms.feasible).any()
    pop = jnp.zeros((n, 2, d), jnp.float32)
    fit = jnp.full((n, 2), jnp.inf, jnp.float32)
    keys = trial_keys(0, n)

    def run(ref):
        return jax.jit(lambda k, b, t: refine_batch(k, b, t, pop, fit, lo, hi, scene, cost,
                                                    CFG, ref))(keys, x, terms)

    pos, got, accepted = run(RefineConfig(steps=15, restarts=0))
    assert not np.asarray(accepted).any()
    np.testing.assert_array_equal(np.asarray(pos), np.asarray(x))
    pos, got, accepted = run(RefineConfig(steps=15, restarts=16))
    assert np.asarray(accepted).all() and np.asarray(got.feasible).all()
    assert np.all((np.asarray(pos) >= np.asarray(lo)) & (np.asarray(pos) <= np.asarray(hi)))
    # the terms returned are those of the returned positions (up to rounding between programs)
    again = jax.vmap(lambda b: evaluate(b, scene, cost, CFG))(pos)
    np.testing.assert_allclose(np.asarray(again.cost), np.asarray(got.cost), rtol=1e-5)
    assert np.asarray(again.feasible).all()
    # distinct keys, distinct restarts: the trials' rescued paths differ
    assert len({tuple(np.round(np.asarray(p), 4)) for p in pos}) == n


def test_refined_trials_do_not_depend_on_the_batch():
    """A trial's refined plan (candidates and restarts) is the same in a batch of 3 as in the
    batch of 6: its descents share chunks with other trials, its numbers are its own. On the
    narrow-gap scene, where some trials' metaheuristic answers are infeasible (restarts run)."""
    scene = parse_scene(GAP_RAW)
    small = dict(SMALL, seed=3)
    ref = REFINES[0]
    plain = planning.plan("iwoa", scene, **small)
    six = planning.plan("iwoa", scene, refine=ref, **small)
    three = planning.plan("iwoa", scene, refine=ref, **dict(small, num_trials=3))
    assert (~plain.success[:3] & six.success[:3]).any()          # a rescue among the three
    np.testing.assert_array_equal(three.waypoints, six.waypoints[:3])
    np.testing.assert_array_equal(np.asarray(three.terms.cost), np.asarray(six.terms.cost)[:3])
    np.testing.assert_array_equal(three.refined, six.refined[:3])
