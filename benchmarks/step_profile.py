"""Where each algorithm's step spends its time: one compiled step and its parts.

    python benchmarks/step_profile.py [--quick] [--algorithms iwoa,pso] [--regime a|b|both]
                                      [--repeats 5]

Regimes: (A) F1 30-D, population 30, 5,000 trials vmapped; (B) one trial of population 4,096
x 100-D (F1's sphere on a 100-D box [-100, 100]^100). ``--quick``: A at 200 trials, B at
512 x 20-D. float32, ``diagnostics=False`` where the config has it.

How a time is taken. Every row is a ``jax.jit`` of a ``lax.scan`` of K iterations of the
vmapped (over trials) piece, compiled ahead of time (compile excluded), run ``--repeats``
times interleaved with the other rows of the same algorithm (round robin, so load drifts hit
all rows alike), median wall time / K. K is 10, cut to 2 when a warm-up run takes more
than 3 s, and 2 from the start for ACO_R archives over 64 (the [m, k, D] block of
``_sum_abs_deviation``: 6.7 GB and seconds per step at 4,096 x 100-D).

* ``step``: the algorithm's own ``step`` from a state of its ``init``, its info stacked as
  ``run`` does. Printed in microseconds per step (the whole batch) and ns per
  particle-dimension (trials x population x dims).
* parts: the algorithm's own functions (``draw``, ``whale_move``, ``sbx_crossover``,
  ``update_best``, ``problem.evaluate``, ...) on inputs of the step's shapes, computed once
  from the init state. A part's input is fed back from its previous output through a one
  element update (so XLA cannot hoist the work out of the loop), its output is carried
  whole (so nothing is dead). The row ``harness`` is that machinery with no work: its time
  is included in every part row and is not subtracted.
* ablations (marked ``abl``): the step re-traced with one library function replaced by a
  cheap stand-in of the same shape (module attribute patched while the ablated step is
  traced, restored after; no library file is changed). The printed cost is step minus
  ablated step: what the component costs inside the fused step.
* XLA's ``cost_analysis()`` of one compiled vmapped step (no loop): flops and bytes
  accessed, and the GFLOP/s and GB/s the measured step time implies. Low GB/s and low
  GFLOP/s together mean the step is bound by neither (per-op overhead, serial reductions,
  transcendental functions, gathers).

Parts overlap (a part may include another's work) and the step fuses them, so parts need
not sum to the step: both and the residual (step - sum of parts that do not nest) are printed.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jiwoa  # noqa: E402
from jiwoa import core  # noqa: E402
from jiwoa.algorithms import aco as aco_mod  # noqa: E402
from jiwoa.algorithms import lattice as lat_mod  # noqa: E402
from jiwoa.algorithms import pso as pso_mod  # noqa: E402
from jiwoa.ops import bees, genetic, whale  # noqa: E402
from jiwoa.ops import population as pop_ops  # noqa: E402
from jiwoa.ops import random as jrandom  # noqa: E402
from jiwoa.problems import functions  # noqa: E402


class Part(NamedTuple):
    """A piece timed on its own: ``prep(key, state, problem, params)`` once per trial, then
    ``fn(key, inputs, problem, params)`` in the loop. ``nested``: included in another part
    (left out of the sum of parts)."""

    label: str
    prep: Callable
    fn: Callable
    nested: bool = False


class Ablation(NamedTuple):
    """The step with ``patches`` ((module, attribute, stand-in), ...) applied while traced."""

    label: str
    patches: tuple
    problem_fitness: Callable | None = None   # replaces the problem's fitness instead


# ----------------------------------------------------------------------------------------------
# Stand-ins (same shapes, next to no work)


def cheap_words(key, num_pairs):
    """``threefry_words`` stand-in: two uint32 arrays from one multiply and xor per word."""
    d = jax.random.key_data(key)
    c = jnp.arange(num_pairs, dtype=jnp.uint32)
    return jrandom.materialize((c * jnp.uint32(0x9E3779B9) ^ d[0],
                                c * jnp.uint32(0x85EBCA6B) ^ d[1]))


def cheap_update_best(positions, fitness, best_position, best_fitness):
    """``update_best`` stand-in: compares row 0 only (no argmin, no dynamic row gather)."""
    better = fitness[0] < best_fitness
    return (jnp.where(better, positions[0], best_position),
            jnp.where(better, fitness[0], best_fitness))


def no_clip(positions, lower, upper):
    return positions


@contextlib.contextmanager
def patched(patches):
    """Set the module attributes of ``patches`` while the block runs, restore them after."""
    saved = [(m, a, getattr(m, a)) for m, a, _ in patches]
    try:
        for m, a, v in patches:
            setattr(m, a, v)
        yield
    finally:
        for m, a, v in saved:
            setattr(m, a, v)


# ----------------------------------------------------------------------------------------------
# Parts every algorithm shares


def state_only(key, state, problem, params):
    return state


def common_parts(num_pairs: int | None):
    parts = [Part("harness (loop + feedback, no work)", state_only,
                  lambda k, s, pr, pa: s.best_fitness, nested=True)]
    if num_pairs is not None:
        parts.append(Part(f"threefry words ({num_pairs} hashes)", state_only,
                          lambda k, s, pr, pa: jrandom.threefry_words(k, num_pairs),
                          nested=True))
    parts += [
        Part("clip_to_box [N, D]", lambda k, s, pr, pa: s.positions,
             lambda k, x, pr, pa: pop_ops.clip_to_box(x, pr.lower, pr.upper)),
        Part("fitness problem.evaluate", lambda k, s, pr, pa: s.positions,
             lambda k, x, pr, pa: pr.evaluate(x)),
        Part("update_best (argmin + row gather)",
             lambda k, s, pr, pa: (s.positions, s.fitness, s.best_position, s.best_fitness),
             lambda k, a, pr, pa: pop_ops.update_best(*a)),
        Part("finite mean of fitness", lambda k, s, pr, pa: s.fitness,
             lambda k, f, pr, pa: genetic.finite_mean(f)),
    ]
    return parts


def common_ablations(modules):
    abl = [Ablation("fitness sum(x^2) -> x[0]", (), problem_fitness=lambda x: x[0]),
           Ablation("update_best -> row 0", ((pop_ops, "update_best", cheap_update_best),)),
           Ablation("clip_to_box -> identity", ((pop_ops, "clip_to_box", no_clip),))]
    if modules:
        abl.insert(0, Ablation("threefry -> multiply-xor words",
                               tuple((m, "threefry_words", cheap_words) for m in modules)))
    return abl


# ----------------------------------------------------------------------------------------------
# Per-algorithm parts


def whale_setup(opt, D):
    cfg = opt.config
    N = cfg.population_size
    with_r2 = cfg.coefficient == "random"
    cosine = cfg.convergence == "cosine"
    third = with_r2 and N > whale._SHARED_INDEX_MAX_POPULATION
    pairs = N + int(cosine) + (N if third else 0)

    def draws(k, s, dtype):
        return whale.draw_whales(k, N, dtype, with_r2=with_r2, extra=cosine)

    def move_inputs(k, s, pr, pa):
        dtype = s.positions.dtype
        d, _ = draws(k, s, dtype)
        a = jnp.asarray(1.5, dtype)
        A = 2.0 * a * d.r1 - a
        C = 2.0 * d.r2 if with_r2 else jnp.asarray(2.0, dtype)
        return (s.positions, s.best_position, d.rand_index, A, C, d.l, d.spiral,
                jnp.asarray(1.0, dtype), jnp.asarray(pa.b, dtype))

    parts = common_parts(pairs) + [
        Part("draw_whales (words -> r1, l, coin, index)", state_only,
             lambda k, s, pr, pa: draws(k, s, s.positions.dtype)),
        Part("whale_move (gather target + update)", move_inputs,
             lambda k, a, pr, pa: whale.whale_move(*a)),
    ]
    return parts, common_ablations([whale])


def pso_setup(opt, D):
    N = opt.config.population_size

    def vel_inputs(k, s, pr, pa):
        r1, r2 = pso_mod.draw(k, N, D, s.positions.dtype)
        vmax = pa.vmax_fraction * (pr.upper - pr.lower)
        return (s.positions, s.velocities, s.personal_best_positions, s.best_position, r1, r2,
                jnp.asarray(0.9, s.positions.dtype), pa.c1, pa.c2, vmax)

    def pos_inputs(k, s, pr, pa):
        v = pso_mod.velocity_update(*vel_inputs(k, s, pr, pa))
        return s.positions, v

    parts = common_parts(N * D) + [
        Part("draw r1, r2 [N, D]", state_only,
             lambda k, s, pr, pa: pso_mod.draw(k, N, D, s.positions.dtype)),
        Part("velocity_update (+ clamp)", vel_inputs,
             lambda k, a, pr, pa: pso_mod.velocity_update(*a)),
        Part("position_update (clip, zero v)", pos_inputs,
             lambda k, a, pr, pa: pso_mod.position_update(a[0], a[1], pr.lower, pr.upper)),
        Part("personal best where [N, D]",
             lambda k, s, pr, pa: (s.positions, s.fitness * 0.99, s.personal_best_positions,
                                   s.personal_best_fitness),
             lambda k, a, pr, pa: (jnp.where((a[1] < a[3])[:, None], a[0], a[2]),
                                   jnp.minimum(a[1], a[3]))),
    ]
    return parts, common_ablations([pso_mod])


def genetic_setup(opt, D):
    cfg = opt.config
    N = cfg.population_size
    P = genetic.num_pairs(N)
    M = 2 * P
    total = 2 * M + P + P * D + M * D
    adaptive = opt.name == "iga"

    def draws(k, s):
        return genetic.draw_generation(k, N, D, s.positions.dtype)

    def sel_inputs(k, s, pr, pa):
        return s.fitness, draws(k, s).candidates

    def gather_inputs(k, s, pr, pa):
        return s.positions, genetic.tournament(s.fitness, draws(k, s).candidates)

    def sbx_inputs(k, s, pr, pa):
        d = draws(k, s)
        pairs = s.positions[genetic.tournament(s.fitness, d.candidates)].reshape(P, 2, -1)
        return pairs[:, 0], pairs[:, 1], d.sbx, d.crossover < 0.9, jnp.asarray(pa.eta_c)

    def mut_inputs(k, s, pr, pa):
        d = draws(k, s)
        children = s.positions[genetic.tournament(s.fitness, d.candidates)][:M] \
            if M == N else jnp.concatenate([s.positions, s.positions[:M - N]])
        return children, d.mutation, jnp.asarray(pa.eta_m)

    def mutate(k, a, pr, pa):
        mask, u = genetic.mutation_mask(a[1], jnp.asarray(1.0 / D, a[1].dtype))
        return genetic.polynomial_mutation(a[0], pr.lower, pr.upper, u, mask, a[2])

    def elit_inputs(k, s, pr, pa):
        d = draws(k, s)
        children = s.positions[genetic.tournament(s.fitness, d.candidates)[:N]]
        return s.positions, s.fitness, children, pr.evaluate(children)

    parts = common_parts((total + 1) // 2) + [
        Part("draw_generation (words -> fields)", state_only, lambda k, s, pr, pa: draws(k, s)),
        Part("tournament (fitness gathers)", sel_inputs,
             lambda k, a, pr, pa: genetic.tournament(*a)),
        Part("parent row gather positions[parents]", gather_inputs,
             lambda k, a, pr, pa: a[0][a[1]]),
        Part("sbx_crossover (log, exp per gene)", sbx_inputs,
             lambda k, a, pr, pa: genetic.sbx_crossover(*a)),
        Part("mutation_mask + polynomial_mutation", mut_inputs, mutate),
        Part(f"elitism ({cfg.num_elites} argmin passes x2 + selects)", elit_inputs,
             lambda k, a, pr, pa: genetic.elitism(*a, cfg.num_elites)),
    ]
    if adaptive:
        from jiwoa.algorithms import iga
        parts.append(Part("adaptive pc / pm (min, mean, ratios)",
                          lambda k, s, pr, pa: s.fitness,
                          lambda k, f, pr, pa: iga.adaptive_probability(
                              f, *iga.population_statistics(f), 0.5, 0.5)))
    abl = common_ablations([genetic]) + [
        Ablation("elitism -> children as they are",
                 ((genetic, "elitism", lambda p, pf, c, cf, ne: (c, cf)),)),
        Ablation("tournament -> first entrant",
                 ((genetic, "tournament", lambda f, c: c[:, 0].astype(jnp.int32)),)),
    ]
    return parts, abl


def bee_setup(opt, D):
    N = opt.config.population_size
    sn, m = bees.num_sources(N)
    guided = opt.name == "iabc"

    def draws(k, s):
        return bees.draw_bees(k, N, D, s.positions.dtype)

    def emp_inputs(k, s, pr, pa):
        d = draws(k, s)
        src = s.positions[:sn]
        partner = bees.partner_index(jnp.arange(sn, dtype=jnp.int32), d.partner_offset[:sn], sn)
        psi = 1.5 * d.psi_unit[:sn] if guided else None
        return src, partner, s.best_position, d.dim[:sn], d.phi[:sn], psi

    def emp_move(k, a, pr, pa):
        src, partner, g, dim, phi, psi = a
        return bees.neighbour_move(src, src[partner], g, dim, phi, psi, pr.lower, pr.upper)

    def roul_inputs(k, s, pr, pa):
        return s.fitness[:sn], draws(k, s).choice_unit[sn:]

    def look_inputs(k, s, pr, pa):
        d = draws(k, s)
        choice = bees.roulette(bees.onlooker_weights(s.fitness[:sn]), d.choice_unit[sn:])
        partner = bees.partner_index(choice, d.partner_offset[sn:], sn)
        psi = 1.5 * d.psi_unit[sn:] if guided else None
        return s.positions[:sn], choice, partner, s.best_position, d.dim[sn:], d.phi[sn:], psi

    def look_move(k, a, pr, pa):
        src, choice, partner, g, dim, phi, psi = a
        return bees.neighbour_move(src[choice], src[partner], g, dim, phi, psi, pr.lower,
                                   pr.upper)

    def bps_inputs(k, s, pr, pa):
        d = draws(k, s)
        choice = bees.roulette(bees.onlooker_weights(s.fitness[:sn]), d.choice_unit[sn:])
        return choice, s.fitness[sn:]

    parts = common_parts(2 * N + (D + 1) // 2) + [
        Part("draw_bees (words -> phi, dim, partner)", state_only,
             lambda k, s, pr, pa: draws(k, s)),
        Part("scout_index (argmax of trials)", lambda k, s, pr, pa: s.trials,
             lambda k, t, pr, pa: bees.scout_index(t, jnp.asarray(1e9, jnp.float32))),
        Part("employed neighbour_move (partner gather + one-hot)", emp_inputs, emp_move),
        Part("greedy_select [SN, D]",
             lambda k, s, pr, pa: (s.positions[:sn], s.fitness[:sn], s.positions[sn:sn + sn]
                                   if 2 * sn <= N else s.positions[:sn], s.fitness[:sn] * 0.99,
                                   s.trials),
             lambda k, a, pr, pa: bees.greedy_select(*a)),
        Part("onlooker_weights + roulette (cumsum, [M, SN] compare)", roul_inputs,
             lambda k, a, pr, pa: bees.roulette(bees.onlooker_weights(a[0]), a[1])),
        Part("onlooker neighbour_move (2 row gathers + one-hot)", look_inputs, look_move),
        Part("best_per_source", bps_inputs,
             lambda k, a, pr, pa: bees.best_per_source(a[0], a[1], sn)),
    ]
    abl = common_ablations([bees]) + [
        Ablation("roulette -> floor(u SN)",
                 ((bees, "roulette", lambda w, u: jnp.minimum(
                     (u * w.shape[0]).astype(jnp.int32), w.shape[0] - 1)),)),
    ]
    return parts, abl


def aco_setup(opt, D):
    k_ = opt.config.population_size
    pairs = -(-(k_ * D + k_) // 2)

    def order_inputs(k, s, pr, pa):
        return s.fitness

    def sample_inputs(k, s, pr, pa):
        u, z = aco_mod._draw(k, k_, D, s.positions.dtype)
        guides = aco_mod.select_guides(aco_mod.guide_probabilities(k_, pa.q, s.positions.dtype),
                                       u)
        return s.positions, guides, z, jnp.asarray(pa.xi, s.positions.dtype)

    def sad_inputs(k, s, pr, pa):
        a = sample_inputs(k, s, pr, pa)
        return a[0], a[0][a[1]]

    def upd_inputs(k, s, pr, pa):
        new = s.positions[::-1] * 0.5
        return s.positions, s.fitness, new, pr.evaluate(new)

    parts = common_parts(pairs) + [
        Part("_draw (words -> erfinv normals)", state_only,
             lambda k, s, pr, pa: aco_mod._draw(k, k_, D, s.positions.dtype)),
        Part("rank archive: _order(stable_ranks) [k, k]", order_inputs,
             lambda k, f, pr, pa: aco_mod._order(aco_mod.stable_ranks(f), k_)),
        Part("select_guides (cumsum, [m, k] compare)",
             lambda k, s, pr, pa: aco_mod._draw(k, k_, D, s.positions.dtype)[0],
             lambda k, u, pr, pa: aco_mod.select_guides(
                 aco_mod.guide_probabilities(k_, pa.q, u.dtype), u)),
        Part("sample_solutions (gather + sigma + clip)", sample_inputs,
             lambda k, a, pr, pa: aco_mod.sample_solutions(*a, pr.lower, pr.upper)),
        Part("  of which _sum_abs_deviation [m, k, D]", sad_inputs,
             lambda k, a, pr, pa: aco_mod._sum_abs_deviation(*a), nested=True),
        Part("update_archive (ranks of 2k + gathers)", upd_inputs,
             lambda k, a, pr, pa: aco_mod.update_archive(*a)),
    ]
    abl = common_ablations([aco_mod]) + [
        Ablation("stable_ranks -> arange, _order -> ranks[:count]",
                 ((aco_mod, "stable_ranks", lambda f: jnp.arange(f.shape[0], dtype=jnp.int32)),
                  (aco_mod, "_order", lambda r, c: r[:c]))),
        Ablation("_sum_abs_deviation -> |centres|",
                 ((aco_mod, "_sum_abs_deviation", lambda a, c: jnp.abs(c)),)),
    ]
    return parts, abl


def lattice_setup(opt, D):
    N = opt.config.population_size

    def slot_inputs(k, s, pr, pa):
        return s.open.remaining

    def gen_inputs(k, s, pr, pa):
        node, offset, _ = lat_mod.expansion_slots(s.open.remaining, N)
        h = pa.lattice_fraction * (pr.upper - pr.lower)
        return s.open, node, offset, h

    def merge_inputs(k, s, pr, pa):
        node, offset, taken = lat_mod.expansion_slots(s.open.remaining, N)
        h = pa.lattice_fraction * (pr.upper - pr.lower)
        pts, axis, sign, is_parent = lat_mod.generate_neighbours(s.open, node, offset, h,
                                                                 pr.lower, pr.upper)
        f = pr.evaluate(pts)
        children = lat_mod.OpenList(positions=pts, fitness=f, axis=axis, sign=sign,
                                    cursor=jnp.zeros((N,), jnp.int32),
                                    remaining=jnp.full((N,), 2 * D - 1, jnp.int32),
                                    filled=~is_parent)
        return s.open, children

    def cheap_merge(old, new):
        C = old.fitness.shape[0]
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([b, a])[:C], old, new)

    parts = common_parts(None) + [
        Part("expansion_slots (cumsum, [N, C] compare)", slot_inputs,
             lambda k, r, pr, pa: lat_mod.expansion_slots(r, N)),
        Part("generate_neighbours (row gathers + one-hot)", gen_inputs,
             lambda k, a, pr, pa: lat_mod.generate_neighbours(*a, pr.lower, pr.upper)),
        Part("merge_open_list ([C, N] + [N, N] ranks, scatter, gathers)", merge_inputs,
             lambda k, a, pr, pa: lat_mod.merge_open_list(*a)),
    ]
    abl = common_ablations([]) + [
        Ablation("merge_open_list -> concatenate + slice",
                 ((lat_mod, "merge_open_list", cheap_merge),)),
    ]
    return parts, abl


SETUPS = {"iwoa": whale_setup, "woa": whale_setup, "pso": pso_setup, "ga": genetic_setup,
          "iga": genetic_setup, "abc": bee_setup, "iabc": bee_setup, "aco": aco_setup,
          "lattice": lattice_setup}


# ----------------------------------------------------------------------------------------------
# The timing machinery


def _flag(out):
    leaf = next(x for x in jax.tree_util.tree_leaves(out) if hasattr(x, "dtype"))
    return jnp.ravel(leaf)[0].astype(jnp.float32) == jnp.float32(-1.2345e-30)  # never true


def _perturb(inputs, flag):
    """``inputs`` (batched) with their first element changed by a zero the compiler cannot
    see: one ``dynamic_update_slice`` per array, in place in the loop carry."""

    def one(x):
        if not hasattr(x, "dtype") or jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            return x
        zeros = (0,) * x.ndim
        first = lax.slice(x, zeros, (1,) * x.ndim)
        first = first ^ flag if x.dtype == jnp.bool_ else first + flag.astype(x.dtype)
        return lax.dynamic_update_slice(x, first, zeros)

    return jax.tree_util.tree_map(one, inputs)


def part_loop(fn, K):
    def loop(keys, inputs, out, problem, params):
        def body(carry, i):
            inp, o = carry
            inp = _perturb(inp, _flag(o))
            ks = jax.vmap(lambda k: jax.random.fold_in(k, i))(keys)
            o = jax.vmap(fn, in_axes=(0, 0, None, None))(ks, inp, problem, params)
            return (inp, o), None

        (inp, o), _ = lax.scan(body, (inputs, out), jnp.arange(K, dtype=jnp.int32))
        return inp, o

    return jax.jit(loop)


def step_loop(opt, K):
    """K vmapped steps in one ``lax.scan`` (each step's key folded from the trial's key)."""
    def loop(keys, state, problem, params):
        def body(s, i):
            ks = jax.vmap(lambda k: jax.random.fold_in(k, i))(keys)
            return jax.vmap(opt.step, in_axes=(0, 0, None, None))(ks, s, problem, params)

        return lax.scan(body, state, jnp.arange(K, dtype=jnp.int32))

    return jax.jit(loop)


def sphere_box(dims):
    return core.Problem(fitness=functions.sphere, lower=np.full(dims, -100.0),
                        upper=np.full(dims, 100.0), name=f"sphere{dims}")


def stepped_state(opt, trials, dims):
    """F1 (30-D) or the sphere on [-100, 100]^dims in float32, and ``trials`` vmapped states
    after init and one real step (ACO's archive sorted, ...): ``(problem, params, step_keys,
    state)``. Shared by ``ga_abc_steps.py`` and ``lattice_merge.py``."""
    base = sphere_box(dims) if dims != 30 else jiwoa.problems.get("F1")
    problem, params = core.prepare(opt, base, None, "float32")
    keys = core.trial_keys(0, trials)
    init_keys, step_keys = jax.vmap(jax.random.split, out_axes=1)(keys)
    state = jax.jit(jax.vmap(opt.init, in_axes=(0, None, None)))(init_keys, problem, params)
    state, _ = jax.jit(jax.vmap(opt.step, in_axes=(0, 0, None, None)))(
        step_keys, state, problem, params)
    return problem, params, step_keys, jax.block_until_ready(state)


class Row(NamedTuple):
    label: str
    kind: str      # "step", "part", "nested", "abl"
    run: Callable  # () -> result (blocked on)
    K: int


def build(label, kind, compile_fn, K):
    """Compile with K; if a warm-up run takes > 3 s, recompile with K = 2."""
    run = compile_fn(K)
    t = time.perf_counter()
    jax.block_until_ready(run())
    if time.perf_counter() - t > 3.0 and K > 2:
        K = 2
        run = compile_fn(K)
        jax.block_until_ready(run())
    return Row(label, kind, run, K)


def profile(name, trials, pop, dims, K, repeats):
    spec = jiwoa.algorithms.get(name)
    config = {"diagnostics": False} if "diagnostics" in spec.config_fields else {}
    opt = spec.make(pop, 500, **config)
    problem, params, step_keys, state = stepped_state(opt, trials, dims)
    parts, ablations = SETUPS[name](opt, dims)
    if name == "aco" and pop > aco_mod._UNROLL_MAX_ARCHIVE:
        K = 2

    one_step = jax.jit(jax.vmap(opt.step, in_axes=(0, 0, None, None)))
    cost = one_step.lower(step_keys, state, problem, params).compile().cost_analysis()
    if isinstance(cost, (list, tuple)):
        cost = cost[0]

    rows = []

    def step_compile(o, pr):
        def c(K_):
            prog = step_loop(o, K_).lower(step_keys, state, pr, params).compile()
            return lambda: prog(step_keys, state, pr, params)
        return c

    rows.append(build("step", "step", step_compile(opt, problem), K))
    for part in parts:
        inputs = jax.jit(jax.vmap(part.prep, in_axes=(0, 0, None, None)))(
            step_keys, state, problem, params)
        out = jax.jit(jax.vmap(part.fn, in_axes=(0, 0, None, None)))(
            step_keys, inputs, problem, params)

        def part_compile(K_, part=part, inputs=inputs, out=out):
            prog = part_loop(part.fn, K_).lower(step_keys, inputs, out, problem,
                                                params).compile()
            return lambda: prog(step_keys, inputs, out, problem, params)

        rows.append(build(part.label, "nested" if part.nested else "part", part_compile, K))
    for ab in ablations:
        pr = problem
        if ab.problem_fitness is not None:
            pr = core.Problem(fitness=ab.problem_fitness, lower=problem.lower,
                              upper=problem.upper, name="standin")
        with patched(ab.patches):
            rows.append(build(ab.label, "abl", step_compile(opt, pr), K))

    times = {r.label: [] for r in rows}
    for _ in range(repeats):  # round robin: every row once per round
        for r in rows:
            t = time.perf_counter()
            jax.block_until_ready(r.run())
            times[r.label].append((time.perf_counter() - t) / r.K)
    med = {k: float(np.median(v)) for k, v in times.items()}
    spread = {k: (float(np.min(v)), float(np.max(v))) for k, v in times.items()}
    return dict(name=name, rows=rows, med=med, spread=spread, cost=cost,
                work=trials * pop * dims)


def report(res, out=print):
    med, work = res["med"], res["work"]
    step = med["step"]
    lo, hi = res["spread"]["step"]
    cost = res["cost"]
    flops, nbytes = float(cost.get("flops", 0.0)), float(cost.get("bytes accessed", 0.0))
    out(f"\n### {jiwoa.algorithms.label(res['name'])}: step {step * 1e6:,.0f} us "
        f"({step / work * 1e9:.2f} ns / particle-dim; min-max {lo * 1e6:,.0f}-{hi * 1e6:,.0f} us)"
        f"; XLA: {flops / 1e6:,.2f} MFLOP, {nbytes / 1e6:,.2f} MB per step -> "
        f"{flops / step / 1e9:.2f} GFLOP/s, {nbytes / step / 1e9:.2f} GB/s")
    out("")
    out("| component | how | us / step | ns / p-d | % of step |")
    out("|---|---|---|---|---|")
    total = 0.0
    for r in res["rows"]:
        if r.kind == "step":
            continue
        t = med[r.label]
        if r.kind == "abl":
            t = step - t
            how = "abl: step - ablated"
        else:
            how = "part (nested)" if r.kind == "nested" else "part"
            if r.kind == "part":
                total += t
        out(f"| {r.label} | {how} | {t * 1e6:,.0f} | {t / work * 1e9:.2f} | "
            f"{100 * t / step:.0f}% |")
    out(f"| **sum of parts (not nested)** | | {total * 1e6:,.0f} | {total / work * 1e9:.2f} | "
        f"{100 * total / step:.0f}% |")
    out(f"| **step** | K = {res['rows'][0].K} | {step * 1e6:,.0f} | {step / work * 1e9:.2f} | "
        "100% |")
    out(f"| residual (step - sum) | | {(step - total) * 1e6:,.0f} | "
        f"{(step - total) / work * 1e9:.2f} | {100 * (step - total) / step:.0f}% |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--algorithms", default=",".join(jiwoa.algorithms.names()))
    ap.add_argument("--regime", choices=("a", "b", "both"), default="both")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    regimes = {"a": (200, 30, 30, 10) if args.quick else (5000, 30, 30, 10),
               "b": (1, 512, 20, 10) if args.quick else (1, 4096, 100, 10)}
    chosen = "ab" if args.regime == "both" else args.regime
    names = [jiwoa.algorithms.canonical(n.strip()) for n in args.algorithms.split(",") if n]
    try:
        load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        load = "?"
    print(f"step_profile: jax {jax.__version__}, {platform.platform()}, "
          f"{jax.devices()[0].platform}, float32; uptime: {load}")
    for reg in chosen:
        trials, pop, dims, K = regimes[reg]
        print(f"\n## Regime {reg.upper()}: {trials} trial(s) x population {pop} x {dims}-D "
              f"(sphere), {args.repeats} interleaved rounds, median")
        for name in names:
            t0 = time.perf_counter()
            res = profile(name, trials, pop, dims, K, args.repeats)
            report(res)
            print(f"\n({time.perf_counter() - t0:.0f} s for this algorithm incl. compiles)",
                  flush=True)
    try:
        load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        load = "?"
    print(f"\nuptime at the end: {load}")


if __name__ == "__main__":
    main()
