"""The 24 noiseless BBOB functions (COCO's ``bbob`` suite) in JAX, with COCO's instances.

What is implemented
-------------------
f1 sphere ... f24 Lunacek bi-Rastrigin, as defined by Hansen, Finck, Ros and Auger,
"Real-parameter black-box optimization benchmarking 2009: noiseless functions definitions"
(INRIA research report RR-6829, the "BBOB document" below), in the form COCO's ``bbob`` suite
computes them (``code-experiments/src/f_*.c``, ``transform_*.c`` and ``suite_bbob.c`` of COCO,
as shipped in ``coco-experiment`` 2.8). Instance ``iid`` of function ``fid`` in dimension
``dim`` is the problem ``cocoex.Suite("bbob", "instances: ...", "")`` calls
``bbob_f{fid}_i{iid}_d{dim}``: same x_opt, f_opt, rotations and function-specific data, and the
same value at every point up to floating-point rounding (tests/test_bbob.py checks every
function, instances 1-15, D = 2, 5, 10, 20 against ``cocoex``).

* Instances are built on the host in NumPy by :func:`instance`, with COCO's legacy generator
  (``suite_bbob_legacy_code.c``): the Park-Miller "minimal standard" generator with a 32-entry
  Bays-Durham shuffle for uniforms, Box-Muller for Gaussians, modified Gram-Schmidt on a matrix of
  Gaussians for rotations, ``x_opt = 8 floor(1e4 u) / 1e4 - 4`` (``-1e-5`` for 0) and
  ``f_opt = clip(round(100 g1 / g2, 2), -1000, 1000)``. Seeds are COCO's: ``fid + 10000 iid``
  (``3 + 10000 iid`` for f4, ``17 + 10000 iid`` for f18), ``+ 1000000`` for the second rotation,
  ``+ 1000 k`` for Gallagher's k-th peak. The arithmetic repeats COCO's operation for operation
  (sequential sums in COCO's order, Python's ``math`` for log, cos, sqrt and pow, i.e. the C
  library COCO itself calls), so the instance arrays should be COCO's bit for bit (x_opt and
  f_opt agree with cocoex to every digit it gives).
* Evaluation is pure JAX (:func:`evaluate`, :func:`evaluate_batch`): ``fid`` is static, the
  instance is data (an :class:`Instance`, a NamedTuple of arrays whose shapes depend only on
  ``fid`` and ``dim``), so one compiled program per (function, dimension) serves every instance,
  and instances stack and vmap (:func:`stack_instances`).
* :func:`problem` wraps one instance as a :class:`jiwoa.Problem` whose fitness is one function
  object per ``fid`` and whose metadata leaves the instance out, so every instance of a function
  and dimension shares one program.

Definitions, function by function (z is the transformed variable; T_osz, T_asy^beta, Lambda^alpha
and f_pen as in the BBOB document, section 0.2; R and Q as listed in :class:`Instance`)::

  f1  sphere              z = x - x_opt
  f2  ellipsoid           z = T_osz(x - x_opt), condition 1e6
  f3  Rastrigin           z = Lambda^10 T_asy^0.2(T_osz(x - x_opt))
  f4  Bueche-Rastrigin    z = s * T_osz(x - x_opt), + 100 f_pen
  f5  linear slope        z = x where x_opt x < 25, else x_opt
  f6  attractive sector   z = Q Lambda^10 R (x - x_opt), value T_osz(.)^0.9
  f7  step ellipsoid      z_hat = Lambda^10 R (x - x_opt), rounded, z = Q z~, + f_pen
  f8  Rosenbrock          z = max(1, sqrt(D)/8) (x - x_opt) + 1
  f9  rotated Rosenbrock  z = max(1, sqrt(D)/8) R x + 1/2
  f10 ellipsoid (rotated) z = T_osz(R (x - x_opt))
  f11 discus              z = T_osz(R (x - x_opt))
  f12 bent cigar          z = R T_asy^0.5(R (x - x_opt))
  f13 sharp ridge         z = Q Lambda^10 R (x - x_opt)
  f14 different powers    z = R (x - x_opt)
  f15 Rastrigin (rotated) z = R Lambda^10 Q T_asy^0.2(T_osz(R (x - x_opt)))
  f16 Weierstrass         z = R Lambda^(1/100) Q T_osz(R (x - x_opt)), + 10/D f_pen
  f17 Schaffers F7        z = Lambda^10 Q T_asy^0.5(R (x - x_opt)), + 10 f_pen
  f18 Schaffers F7 (ill)  as f17 with Lambda^1000
  f19 Griewank-Rosenbrock z = max(1, sqrt(D)/8) R x + 1/2
  f20 Schwefel            x_hat = 2 (1+-) x, z = 100 (Lambda^10 (z_hat - 2|x_opt|) + 2|x_opt|)
  f21 Gallagher 101 peaks
  f22 Gallagher 21 peaks
  f23 Katsuura            z = Q Lambda^100 R (x - x_opt), + f_pen
  f24 Lunacek bi-Rastrigin

COCO's details, and where COCO and the BBOB document differ (this module follows COCO):

* f4: x_opt's odd-numbered coordinates (1, 3, ...: indices 0, 2, ...) are made positive.
* f5: x_opt = +-5 (the signs of the usual x_opt); where x_opt_i x_i >= 25, z_i = x_opt_i.
* f6: the value is T_osz(sum (s_i z_i)^2)^0.9 + f_opt, T_osz as COCO applies it (not every
  version of the report has it).
* f7: the rounding test is |z_hat_i| > 0.5 (the document has no absolute value); the step
  ellipsoid's penalty factor is 1.
* f8: x_opt is 0.75 times the usual x_opt (so in [-3, 3]).
* f9, f19: x_opt = R^T 1 / (2 max(1, sqrt(D)/8)), COCO's best parameter.
* f12: x_opt comes from seed ``fid + 10000 iid + 1000000`` (the rotation's seed).
* f20: x_opt = +-4.2096874633 / 2 (COCO's best parameter) while the transformation uses COCO's
  4.2096874637 / 2; f(x_opt) - f_opt is about 2e-15 (below f_opt's rounding), not 0.
* f21, f22: COCO's peak conditionings are 1000^(j / (P - 2)) (the first peak: sqrt(1000) for 101
  peaks, 1000 for 21) raised to ``perm / (D - 1) - 0.5``: the document's C_i, with COCO's
  condition the square root of the document's alpha_i.
* f23: each coordinate's factor is raised to 10 / D^1.2 before the product (the same function,
  rounded as COCO does).

x_opt lies in [-4, 4]^D for every function but f5, whose x_opt has |x_opt_i| = 5 (COCO's
guarantee; f8's lies in [-3, 3], f20's and f24's coordinates are +-2.1048 and +-1.25).

Precision: the instance data are COCO's (see above). Evaluation differs from COCO's C only in
rounding: XLA sums matrix-vector products and reductions in its own order, and its CPU backend
contracts ``a * b + c`` into fused multiply-adds (cocoex's compiled C has none), so z
differs from COCO's in the last bit or two (XLA's sin, cos, log, sqrt and pow gave glibc's
results on every sample tried, its exp is at most one ulp off). In float64 the values then agree
with cocoex to about 1e-14 relative (at most 3e-13, but 1e-12 for f22 and f23), except where the
function itself amplifies z's last bit:
f16 Weierstrass (cos of 2 pi 3^11 (z + 1/2), arguments near 1e6) and f19 Griewank-Rosenbrock
(cos s_i with s_i up to 1e5 in the box, more outside), about 1e-10 and 4e-10 at worst
(tests/test_bbob.py). The points where a last-bit difference could change a value by more are
the discontinuities of f7 (rounding at .5), f6 (the sign test z_i x_opt_i > 0) and f5
(x x_opt = 25), which random points do not hit. ``dim`` is any integer >= 2: COCO's suite has
2, 3, 5, 10, 20, 40, and its C code stops at 44 (fixed buffers), where this module continues the
same generator. ``iid`` is 1..100000 (so every seed stays below 2^31, as COCO's generator needs).

Longer than 450 lines: the 24 functions, COCO's instance generator and the suite layout are one
definition (split, a function would sit apart from the generator that makes its data).
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.core import Problem, validate_bounds

__all__ = ["FUNCTIONS", "GROUPS", "MAX_INSTANCE", "SUITE_PEAKS", "Instance", "instance",
           "stack_instances", "evaluate", "evaluate_batch", "batch_evaluator", "problem",
           "fitness", "SuiteData", "suite_instance", "suite_fitness", "group_of"]

FUNCTIONS: dict[int, str] = {
    1: "sphere", 2: "ellipsoid", 3: "rastrigin", 4: "bueche_rastrigin", 5: "linear_slope",
    6: "attractive_sector", 7: "step_ellipsoid", 8: "rosenbrock", 9: "rosenbrock_rotated",
    10: "ellipsoid_rotated", 11: "discus", 12: "bent_cigar", 13: "sharp_ridge",
    14: "different_powers", 15: "rastrigin_rotated", 16: "weierstrass", 17: "schaffers_f7",
    18: "schaffers_f7_ill_conditioned", 19: "griewank_rosenbrock", 20: "schwefel",
    21: "gallagher_101", 22: "gallagher_21", 23: "katsuura", 24: "lunacek_bi_rastrigin",
}
GROUPS: dict[str, tuple[int, ...]] = {
    "separable": (1, 2, 3, 4, 5),
    "moderate": (6, 7, 8, 9),
    "ill-conditioned": (10, 11, 12, 13, 14),
    "multimodal": (15, 16, 17, 18, 19),
    "weakly-structured": (20, 21, 22, 23, 24),
}
MAX_INSTANCE = 100_000
SUITE_PEAKS = 101   # Gallagher's peaks in the suite layout (f21's 101; f22's 21 are padded)


def group_of(fid: int) -> str:
    """The name of the BBOB group of function ``fid`` (a key of :data:`GROUPS`)."""
    fid = _check_fid(fid)
    return next(name for name, fids in GROUPS.items() if fid in fids)

# ----------------------------------------------------------------------------------------------
# Checks (host, before anything is traced)


def _check_int(value: Any, name: str, low: int, high: int | None) -> int:
    accepted = f"an integer in {low}..{high}" if high is not None else f"an integer >= {low}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be {accepted}; got {value!r}")
    value = int(value)
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name} must be {accepted}; got {value}")
    return value


def _check_fid(fid: Any) -> int:
    return _check_int(fid, "fid", 1, 24)


def _check_iid(iid: Any) -> int:
    return _check_int(iid, "iid", 1, MAX_INSTANCE)


def _check_dim(dim: Any) -> int:
    return _check_int(dim, "dim", 2, None)


# ----------------------------------------------------------------------------------------------
# COCO's legacy generator (suite_bbob_legacy_code.c), reproduced on the host

_PM_MODULUS = 2147483647


def _uniform(n: int, seed: int) -> np.ndarray:
    """``n`` uniforms in (0, 1] from ``seed``: COCO's ``bbob2009_unif``.

    Park-Miller (a = 16807, m = 2^31 - 1, Schrage's decomposition) with a 32-entry Bays-Durham
    shuffle warmed up by 40 steps; an exact 0 becomes 1e-99.
    """
    state = max(abs(int(seed)), 1)
    table = [0] * 32
    for i in range(39, -1, -1):
        t = state // 127773
        state = 16807 * (state - t * 127773) - 2836 * t
        if state < 0:
            state += _PM_MODULUS
        if i < 32:
            table[i] = state
    pick = table[0]
    out = np.empty(n)
    for i in range(n):
        t = state // 127773
        state = 16807 * (state - t * 127773) - 2836 * t
        if state < 0:
            state += _PM_MODULUS
        t = pick // 67108865
        pick = table[t]
        table[t] = state
        u = pick / 2.147483647e9
        out[i] = u if u != 0.0 else 1e-99
    return out


def _gauss(n: int, seed: int) -> np.ndarray:
    """``n`` standard normals from ``seed`` (Box-Muller on 2n uniforms): ``bbob2009_gauss``."""
    u = _uniform(2 * n, seed).tolist()
    g = np.empty(n)
    for i in range(n):
        v = math.sqrt(-2 * math.log(u[i])) * math.cos(2 * math.pi * u[n + i])
        g[i] = v if v != 0.0 else 1e-99
    return g


def _seq_sum(terms: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sum along ``axis`` strictly left to right (as COCO's C loops do)."""
    return np.take(np.cumsum(terms, axis=axis), -1, axis=axis)


def _rotation(seed: int, dim: int) -> np.ndarray:
    """COCO's ``bbob2009_compute_rotation``: Gram-Schmidt (modified, column by column) on
    a ``dim x dim`` matrix of Gaussians filled column-major. Rows are the first index."""
    b = _gauss(dim * dim, seed).reshape(dim, dim).T.copy()   # b[i, j] = g[j * dim + i]
    for i in range(dim):
        for j in range(i):
            prod = _seq_sum(b[:, i] * b[:, j])
            b[:, i] = b[:, i] - prod * b[:, j]
        norm = math.sqrt(_seq_sum(b[:, i] * b[:, i]))
        b[:, i] = b[:, i] / norm
    return b


def _xopt(seed: int, dim: int) -> np.ndarray:
    """COCO's ``bbob2009_compute_xopt``: 8 floor(1e4 u) / 1e4 - 4, an exact 0 made -1e-5."""
    u = _uniform(dim, seed)
    x = 8 * np.floor(1e4 * u) / 1e4 - 4
    return np.where(x == 0.0, -1e-5, x)


def _fopt(fid: int, iid: int) -> float:
    """COCO's ``bbob2009_compute_fopt``: round(100 g1 / g2, 2) clipped to [-1000, 1000]."""
    base = {4: 3, 18: 17}.get(fid, fid)
    seed = base + 10000 * iid
    g1 = float(_gauss(1, seed)[0])
    g2 = float(_gauss(1, seed + 1)[0])
    return min(1000.0, max(-1000.0, math.floor(100.0 * 100.0 * g1 / g2 + 0.5) / 100.0))


def _powers(base: float, dim: int, scale: float = 1.0) -> np.ndarray:
    """``base ** (scale * i / (dim - 1))`` for i = 0..dim-1, with the C library's pow."""
    return np.array([math.pow(base, scale * i / (dim - 1.0)) for i in range(dim)])


def _compose(left: np.ndarray, diag: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``left diag(diag) right`` summed as COCO does: sum_k (left_ik diag_k) right_kj."""
    terms = (left * diag[None, :])[:, None, :] * right.T[None, :, :]   # [i, j, k]
    return _seq_sum(terms, axis=-1)


# ----------------------------------------------------------------------------------------------
# Instances


class Instance(NamedTuple):
    """One BBOB instance as data (host NumPy arrays from :func:`instance`).

    Every instance of one function and dimension has the same fields and shapes, so one compiled
    program serves them all; fields a function does not use hold the identity, ones or empty
    arrays.

    Attributes:
      x_opt: ``[D]`` the global minimiser (COCO's best parameter).
      f_opt: ``[]`` the optimal value (COCO's f_opt; f(x_opt) = f_opt but for f20, see above).
      R: ``[D, D]`` the rotation R of the BBOB document (the first one applied to x).
      Q: ``[D, D]`` the rotation Q (identity where the function has none).
      M: ``[D, D]`` the linear map COCO applies in one step, multiplied out in COCO's order
        (``Q Lambda R`` for f6, f13, f23; ``R Lambda Q`` for f15, f16; ``Lambda Q`` for f17,
        f18; ``Lambda R`` for f7, f24; ``max(1, sqrt(D)/8) R`` for f9, f19; else the identity).
      sign: ``[D]`` the 1+- vector of f20 and f24 (ones elsewhere).
      peaks: ``[P, D]`` Gallagher's local optima in the rotated frame, ``R y_i`` (P = 101 for
        f21, 21 for f22, 0 elsewhere); ``peaks[0] = R x_opt``.
      scales: ``[P, D]`` the diagonals of Gallagher's C_i, per rotated coordinate.
      heights: ``[P]`` Gallagher's peak heights w_i.
    """

    x_opt: Any
    f_opt: Any
    R: Any
    Q: Any
    M: Any
    sign: Any
    peaks: Any
    scales: Any
    heights: Any


def _gallagher(rseed: int, dim: int, peaks: int) -> dict[str, np.ndarray]:
    """f21 / f22's data: COCO's ``f_gallagher_bbob_problem_allocate``."""
    if peaks == 101:
        first_condition, b, c = math.sqrt(1000.0), 10.0, 5.0
    else:
        first_condition, b, c = 1000.0, 9.8, 4.9
    rot = _rotation(rseed, dim)
    order = np.argsort(_uniform(peaks - 1, rseed), kind="stable")
    conditions = [first_condition] + [math.pow(1000.0, order[i - 1] / float(peaks - 2))
                                      for i in range(1, peaks)]
    heights = np.array([10.0] + [(i - 1) / float(peaks - 2) * (9.1 - 1.1) + 1.1
                                 for i in range(1, peaks)])
    scales = np.empty((peaks, dim))
    for i in range(peaks):
        perm = np.argsort(_uniform(dim, rseed + 1000 * i), kind="stable")
        scales[i] = [math.pow(conditions[i], perm[j] / (dim - 1.0) - 0.5) for j in range(dim)]
    u = _uniform(dim * peaks, rseed)
    x_opt = 0.8 * (b * u[:dim] - c)
    y = b * u.reshape(peaks, dim) - c                                  # y[j, k]
    local = _seq_sum(rot[:, None, :] * y[None, :, :], axis=-1)         # [i, j] = sum_k rot y
    local[:, 0] = local[:, 0] * 0.8
    return dict(x_opt=x_opt, R=rot, peaks=local.T.copy(), scales=scales, heights=heights)


def _build(fid: int, iid: int, dim: int) -> dict[str, Any]:
    """The fields of instance ``iid`` of function ``fid`` in ``dim`` dimensions (float64)."""
    rseed = {4: 3, 18: 17}.get(fid, fid) + 10000 * iid
    eye = np.eye(dim)
    out: dict[str, Any] = dict(f_opt=np.float64(_fopt(fid, iid)), R=eye, Q=eye, M=eye,
                               sign=np.ones(dim), peaks=np.zeros((0, dim)),
                               scales=np.zeros((0, dim)), heights=np.zeros(0))
    sqrt10 = math.sqrt(10.0)
    if fid in (1, 2, 3):
        out["x_opt"] = _xopt(rseed, dim)
    elif fid == 4:
        x = _xopt(rseed, dim)
        x[0::2] = np.abs(x[0::2])
        out["x_opt"] = x
    elif fid == 5:
        out["x_opt"] = np.where(_xopt(rseed, dim) < 0.0, -5.0, 5.0)
    elif fid in (6, 13, 23):
        r, q = _rotation(rseed, dim), _rotation(rseed + 1000000, dim)
        lam = _powers(10.0 if fid == 23 else sqrt10, dim)
        out.update(x_opt=_xopt(rseed, dim), R=r, Q=q, M=_compose(q, lam, r))
    elif fid == 7:
        r, q = _rotation(rseed, dim), _rotation(rseed + 1000000, dim)
        c1 = np.array([math.sqrt(math.pow(100.0 / 10.0, i / float(dim - 1)))
                       for i in range(dim)])
        out.update(x_opt=_xopt(rseed, dim), R=r, Q=q, M=c1[:, None] * r)
    elif fid == 8:
        out["x_opt"] = _xopt(rseed, dim) * 0.75
    elif fid in (9, 19):
        r = _rotation(rseed, dim)
        factor = max(1.0, math.sqrt(dim) / 8.0)
        m = factor * r if fid == 9 else r * factor
        out.update(R=r, M=m, x_opt=_seq_sum(r if fid == 9 else m, axis=0) / (2.0 * factor))
    elif fid in (10, 11, 14):
        out.update(x_opt=_xopt(rseed, dim), R=_rotation(rseed + 1000000, dim))
    elif fid == 12:
        out.update(x_opt=_xopt(rseed + 1000000, dim), R=_rotation(rseed + 1000000, dim))
    elif fid in (15, 16):
        r, q = _rotation(rseed + 1000000, dim), _rotation(rseed, dim)
        lam = _powers(sqrt10 if fid == 15 else 1.0 / math.sqrt(100.0), dim)
        out.update(x_opt=_xopt(rseed, dim), R=r, Q=q, M=_compose(r, lam, q))
    elif fid in (17, 18):
        r, q = _rotation(rseed + 1000000, dim), _rotation(rseed, dim)
        lam = _powers(math.sqrt(10.0 if fid == 17 else 1000.0), dim)
        out.update(x_opt=_xopt(rseed, dim), R=r, Q=q, M=q * lam[:, None])
    elif fid == 20:
        sign = np.where(_uniform(dim, rseed) - 0.5 < 0.0, -1.0, 1.0)
        out.update(sign=sign, x_opt=sign * (0.5 * 4.2096874633))
    elif fid in (21, 22):
        out.update(_gallagher(rseed, dim, 101 if fid == 21 else 21))
    elif fid == 24:
        r, q = _rotation(rseed, dim), _rotation(rseed + 1000000, dim)
        sign = np.where(_gauss(dim, rseed) < 0.0, -1.0, 1.0)
        c1 = _powers(math.sqrt(100.0), dim)
        out.update(x_opt=sign * (0.5 * 2.5), sign=sign, R=r, Q=q, M=c1[:, None] * r)
    return out


@functools.lru_cache(maxsize=256)   # about 1.3 ms an instance to rebuild (D = 20)
def _instance64(fid: int, iid: int, dim: int) -> Instance:
    fields = _build(fid, iid, dim)
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in fields.items()}
    for a in arrays.values():
        a.flags.writeable = False
    return Instance(**arrays)


def instance(fid: int, iid: int, dim: int, dtype: Any = np.float64) -> Instance:
    """Instance ``iid`` of BBOB function ``fid`` in ``dim`` dimensions, as host NumPy arrays.

    ``dtype`` (float64 by default, or float32) is the arrays' dtype; the float64 arrays are
    built once, cached and read-only. ValueError for ``fid`` not in 1..24, ``iid`` not in
    1..MAX_INSTANCE, ``dim`` < 2 or another dtype.
    """
    fid, iid, dim = _check_fid(fid), _check_iid(iid), _check_dim(dim)
    dt = np.dtype(dtype) if dtype is not None else np.dtype(np.float64)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64; got {dtype!r}")
    inst = _instance64(fid, iid, dim)
    return inst if dt == np.float64 else Instance(*(a.astype(dt) for a in inst))


def stack_instances(instances) -> Instance:
    """Several instances of one function and dimension as one Instance with a leading axis
    (for ``jax.vmap`` over instances). ValueError when their shapes differ."""
    instances = list(instances)
    if not instances:
        raise ValueError("stack_instances needs at least one instance")
    shapes = {tuple(np.shape(a) for a in inst) for inst in instances}
    if len(shapes) != 1:
        raise ValueError("stack_instances needs instances of one function and dimension; got "
                         f"{len(shapes)} different shapes")
    return Instance(*(np.stack(leaves) for leaves in zip(*instances)))


# ----------------------------------------------------------------------------------------------
# Transformations (BBOB document, section 0.2), in JAX

_HIGHEST = jax.lax.Precision.HIGHEST


def _mv(m: jax.Array, v: jax.Array) -> jax.Array:
    """Matrix-vector product at full precision (no TF32 on GPUs)."""
    return jnp.dot(m, v, precision=_HIGHEST)


def _oscillate(x: jax.Array) -> jax.Array:
    """T_osz elementwise (COCO's transform_vars_oscillate / transform_obj_oscillate)."""
    ax = jnp.abs(x)
    t = jnp.log(jnp.where(ax > 0, ax, 1.0)) / 0.1
    pos = jnp.power(jnp.exp(t + 0.49 * (jnp.sin(t) + jnp.sin(0.79 * t))), 0.1)
    neg = -jnp.power(jnp.exp(t + 0.49 * (jnp.sin(0.55 * t) + jnp.sin(0.31 * t))), 0.1)
    return jnp.where(x > 0, pos, jnp.where(x < 0, neg, jnp.zeros_like(x)))


def _asymmetric(x: jax.Array, coef: jax.Array) -> jax.Array:
    """T_asy^beta: x_i^(1 + coef_i sqrt(x_i)) where x_i > 0, coef_i = beta i / (D - 1)."""
    safe = jnp.where(x > 0, x, 1.0)
    return jnp.where(x > 0, jnp.power(safe, 1.0 + coef * jnp.sqrt(safe)), x)


def _penalty(x: jax.Array) -> jax.Array:
    """f_pen: sum of max(0, |x_i| - 5)^2."""
    return jnp.sum(jnp.maximum(jnp.abs(x) - 5.0, 0.0) ** 2)


def _rastrigin(z: jax.Array, dim: int) -> jax.Array:
    return 10.0 * (dim - jnp.sum(jnp.cos(2.0 * math.pi * z))) + jnp.sum(z * z)


def _rosenbrock(z: jax.Array) -> jax.Array:
    a = z[:-1] * z[:-1] - z[1:]
    b = z[:-1] - 1.0
    return 100.0 * jnp.sum(a * a) + jnp.sum(b * b)


@functools.lru_cache(maxsize=None)
def _constants(dim: int) -> dict[str, np.ndarray]:
    """Host float64 constants that depend only on the dimension (C-library pow)."""
    i = np.arange(dim, dtype=np.float64)
    return dict(
        cond1e6=_powers(1.0e6, dim),                       # f2, f10
        cond10_half=_powers(10.0, dim, 0.5),               # f3, f20: 10^(i / (2 (D - 1)))
        brs=_powers(math.sqrt(10.0), dim),                 # f4
        slope=_powers(math.sqrt(100.0), dim),              # f5
        cond100=_powers(100.0, dim),                       # f7
        asy02=(0.2 * i) / (dim - 1.0),                     # T_asy^0.2
        asy05=(0.5 * i) / (dim - 1.0),                     # T_asy^0.5
        powers14=2.0 + (4.0 * i) / (dim - 1.0),            # f14
        index1=i + 1.0,                                    # f23
        even=(np.arange(dim) % 2 == 0).astype(np.float64),  # f4
    )


_WEIERSTRASS_A = np.array([math.pow(0.5, k) for k in range(12)])
_WEIERSTRASS_B = np.array([math.pow(3.0, k) for k in range(12)])
_WEIERSTRASS_F0 = 0.0
for _k in range(12):
    _WEIERSTRASS_F0 += _WEIERSTRASS_A[_k] * math.cos(2 * math.pi * _WEIERSTRASS_B[_k] * 0.5)
del _k
_KATSUURA_POW2 = np.array([math.pow(2.0, j) for j in range(1, 33)])
_SCHWEFEL_SHIFT = 2.0 * (0.5 * 4.2096874637)   # 2 |x_opt_i| inside COCO's transformation


# ----------------------------------------------------------------------------------------------
# The functions. Each takes (x [D], inst with leaves of x's dtype, dim) -> scalar.


def _f1(x, inst, dim, c):
    # f1 sphere: sum z^2 + f_opt, z = x - x_opt
    z = x - inst.x_opt
    return jnp.sum(z * z) + inst.f_opt


def _f2(x, inst, dim, c):
    # f2 separable ellipsoid: sum 10^(6 i/(D-1)) z_i^2 + f_opt, z = T_osz(x - x_opt)
    z = _oscillate(x - inst.x_opt)
    return jnp.sum(c["cond1e6"] * z * z) + inst.f_opt


def _f3(x, inst, dim, c):
    # f3 Rastrigin: 10 (D - sum cos 2 pi z) + |z|^2 + f_opt,
    # z = Lambda^10 T_asy^0.2(T_osz(x - x_opt))
    z = c["cond10_half"] * _asymmetric(_oscillate(x - inst.x_opt), c["asy02"])
    return _rastrigin(z, dim) + inst.f_opt


def _f4(x, inst, dim, c):
    # f4 Bueche-Rastrigin: 10 (D - sum cos 2 pi z) + |z|^2 + 100 f_pen + f_opt,
    # z = s T_osz(x - x_opt), s_i = 10^(i/(2(D-1))), times 10 where z_i > 0 and i even (0-based)
    y = _oscillate(x - inst.x_opt)
    factor = jnp.where((y > 0) & (c["even"] > 0), c["brs"] * 10.0, c["brs"])
    z = factor * y
    return (_rastrigin(z, dim) + inst.f_opt) + 100.0 * _penalty(x)


def _f5(x, inst, dim, c):
    # f5 linear slope: sum 5 |s_i| - s_i z_i + f_opt, s_i = sign(x_opt_i) 10^(i/(D-1)),
    # z_i = x_i where x_opt_i x_i < 25, else x_opt_i
    s = jnp.where(inst.x_opt > 0, c["slope"], -c["slope"])
    z = jnp.where(x * inst.x_opt < 25.0, x, inst.x_opt)
    return jnp.sum(5.0 * jnp.abs(s) - s * z) + inst.f_opt


def _f6(x, inst, dim, c):
    # f6 attractive sector: T_osz(sum (s_i z_i)^2)^0.9 + f_opt, z = Q Lambda^10 R (x - x_opt),
    # s_i = 100 where z_i x_opt_i > 0, else 1
    z = _mv(inst.M, x - inst.x_opt)
    raw = jnp.sum(jnp.where(inst.x_opt * z > 0, 100.0 * 100.0 * z * z, z * z))
    return jnp.power(_oscillate(raw), 0.9) + inst.f_opt


def _f7(x, inst, dim, c):
    # f7 step ellipsoid: 0.1 max(|z_hat_1| / 1e4, sum 100^(i/(D-1)) z_i^2) + f_pen + f_opt,
    # z_hat = Lambda^10 R (x - x_opt), z~ = round(z_hat) where |z_hat| > 0.5, else
    # round(10 z_hat) / 10, z = Q z~ (round(v) = floor(v + 0.5), as COCO)
    pen = _penalty(x)
    zhat = _mv(inst.M, x - inst.x_opt)
    zt = jnp.where(jnp.abs(zhat) > 0.5, jnp.floor(zhat + 0.5), jnp.floor(10.0 * zhat + 0.5) / 10.0)
    z = _mv(inst.Q, zt)
    core = jnp.sum(c["cond100"] * z * z)
    return 0.1 * jnp.maximum(jnp.abs(zhat[0]) * 1.0e-4, core) + pen + inst.f_opt


def _f8(x, inst, dim, c):
    # f8 Rosenbrock: sum 100 (z_i^2 - z_{i+1})^2 + (z_i - 1)^2 + f_opt,
    # z = max(1, sqrt(D)/8) (x - x_opt) + 1
    factor = max(1.0, math.sqrt(dim) / 8.0)
    z = factor * (x - inst.x_opt) + 1.0
    return _rosenbrock(z) + inst.f_opt


def _f9(x, inst, dim, c):
    # f9 rotated Rosenbrock: as f8 with z = max(1, sqrt(D)/8) R x + 1/2
    z = 0.5 + _mv(inst.M, x)
    return _rosenbrock(z) + inst.f_opt


def _f10(x, inst, dim, c):
    # f10 ellipsoid: sum 10^(6 i/(D-1)) z_i^2 + f_opt, z = T_osz(R (x - x_opt))
    z = _oscillate(_mv(inst.R, x - inst.x_opt))
    return jnp.sum(c["cond1e6"] * z * z) + inst.f_opt


def _f11(x, inst, dim, c):
    # f11 discus: 1e6 z_1^2 + sum_{i>1} z_i^2 + f_opt, z = T_osz(R (x - x_opt))
    z = _oscillate(_mv(inst.R, x - inst.x_opt))
    return (1.0e6 * z[0] * z[0] + jnp.sum(z[1:] * z[1:])) + inst.f_opt


def _f12(x, inst, dim, c):
    # f12 bent cigar: z_1^2 + 1e6 sum_{i>1} z_i^2 + f_opt, z = R T_asy^0.5(R (x - x_opt))
    z = _mv(inst.R, _asymmetric(_mv(inst.R, x - inst.x_opt), c["asy05"]))
    return (z[0] * z[0] + jnp.sum(1.0e6 * z[1:] * z[1:])) + inst.f_opt


def _f13(x, inst, dim, c):
    # f13 sharp ridge: z_1^2 + 100 sqrt(sum_{i>1} z_i^2) + f_opt, z = Q Lambda^10 R (x - x_opt)
    z = _mv(inst.M, x - inst.x_opt)
    return (100.0 * jnp.sqrt(jnp.sum(z[1:] * z[1:])) + z[0] * z[0]) + inst.f_opt


def _f14(x, inst, dim, c):
    # f14 different powers: sqrt(sum |z_i|^(2 + 4 i/(D-1))) + f_opt, z = R (x - x_opt)
    z = _mv(inst.R, x - inst.x_opt)
    return jnp.sqrt(jnp.sum(jnp.power(jnp.abs(z), c["powers14"]))) + inst.f_opt


def _f15(x, inst, dim, c):
    # f15 Rastrigin (rotated): as f3 with z = R Lambda^10 Q T_asy^0.2(T_osz(R (x - x_opt)))
    y = _asymmetric(_oscillate(_mv(inst.R, x - inst.x_opt)), c["asy02"])
    return _rastrigin(_mv(inst.M, y), dim) + inst.f_opt


def _f16(x, inst, dim, c):
    # f16 Weierstrass: 10 (1/D sum_i sum_k 1/2^k cos(2 pi 3^k (z_i + 1/2)) - f0)^3
    # + 10/D f_pen + f_opt, z = R Lambda^(1/100) Q T_osz(R (x - x_opt))
    z = _mv(inst.M, _oscillate(_mv(inst.R, x - inst.x_opt)))
    ak = jnp.asarray(_WEIERSTRASS_A, x.dtype)
    bk = jnp.asarray(_WEIERSTRASS_B, x.dtype)
    terms = jnp.cos((2.0 * math.pi * (z + 0.5))[:, None] * bk[None, :]) * ak[None, :]
    t = jnp.sum(terms) / dim - _WEIERSTRASS_F0
    return (10.0 * (t * t * t) + inst.f_opt) + (10.0 / dim) * _penalty(x)


def _f17(x, inst, dim, c):
    # f17 / f18 Schaffers F7: (1/(D-1) sum sqrt(s_i) + sqrt(s_i) sin^2(50 s_i^(1/5)))^2
    # + 10 f_pen + f_opt, s_i = sqrt(z_i^2 + z_{i+1}^2), z = Lambda^10 Q T_asy^0.5(R (x - x_opt))
    # (Lambda^1000 for f18)
    z = _mv(inst.M, _asymmetric(_mv(inst.R, x - inst.x_opt), c["asy05"]))
    s = z[:-1] * z[:-1] + z[1:] * z[1:]
    sn = jnp.sin(50.0 * jnp.power(s, 0.1))
    r = jnp.sum(jnp.power(s, 0.25) * (1.0 + sn * sn)) / (dim - 1.0)
    return (r * r + inst.f_opt) + 10.0 * _penalty(x)


def _f19(x, inst, dim, c):
    # f19 Griewank-Rosenbrock: 10/(D-1) sum (s_i/4000 - cos s_i) + 10 + f_opt,
    # s_i = 100 (z_i^2 - z_{i+1})^2 + (z_i - 1)^2, z = max(1, sqrt(D)/8) R x + 1/2
    z = _mv(inst.M, x) + 0.5
    a = z[:-1] * z[:-1] - z[1:]
    b = 1.0 - z[:-1]
    s = 100.0 * a * a + b * b
    return (10.0 + 10.0 * jnp.sum(s / 4000.0 - jnp.cos(s)) / (dim - 1.0)) + inst.f_opt


def _f20(x, inst, dim, c):
    # f20 Schwefel: -1/(100 D) sum z_i sin(sqrt|z_i|) + 4.189828872724339 + 100 f_pen(z/100)
    # + f_opt, x_hat = 2 (1+-) x, z_hat_1 = x_hat_1, z_hat_i = x_hat_i + 0.25 (x_hat_{i-1} -
    # 2|x_opt_{i-1}|), z = 100 (Lambda^10 (z_hat - 2|x_opt|) + 2|x_opt|)
    y = 2.0 * (inst.sign * x)
    zhat = jnp.concatenate([y[:1], y[1:] + 0.25 * (y[:-1] - _SCHWEFEL_SHIFT)])
    z = 100.0 * (c["cond10_half"] * (zhat - _SCHWEFEL_SHIFT) + _SCHWEFEL_SHIFT)
    pen = jnp.sum(jnp.maximum(jnp.abs(z) - 500.0, 0.0) ** 2)
    total = jnp.sum(z * jnp.sin(jnp.sqrt(jnp.abs(z))))
    return 0.01 * (pen + 418.9828872724339 - total / dim) + inst.f_opt


def _f21(x, inst, dim, c):
    # f21 / f22 Gallagher: T_osz(10 - max_i w_i exp(-1/(2D) (x - y_i)^T R^T C_i R (x - y_i)))^2
    # + f_pen + f_opt (101 or 21 peaks)
    d = _mv(inst.R, x)[None, :] - inst.peaks
    quad = jnp.sum(inst.scales * d * d, axis=1)
    best = jnp.maximum(jnp.max(inst.heights * jnp.exp((-0.5 / dim) * quad)), 0.0)
    f = _oscillate(10.0 - best)
    return (f * f + _penalty(x)) + inst.f_opt


def _f23(x, inst, dim, c):
    # f23 Katsuura: 10/D^2 (prod_i (1 + i sum_j |2^j z_i - [2^j z_i]| / 2^j)^(10/D^1.2) - 1)
    # + f_pen + f_opt, z = Q Lambda^100 R (x - x_opt), j = 1..32 ([v] = floor(v + 0.5))
    z = _mv(inst.M, x - inst.x_opt)
    p2 = jnp.asarray(_KATSUURA_POW2, x.dtype)
    t = p2[None, :] * z[:, None]
    frac = jnp.sum(jnp.abs(t - jnp.floor(t + 0.5)) / p2[None, :], axis=1)
    factors = jnp.power(1.0 + c["index1"] * frac, 10.0 / math.pow(dim, 1.2))
    return (10.0 / (dim * dim) * (-1.0 + jnp.prod(factors)) + inst.f_opt) + _penalty(x)


def _f24(x, inst, dim, c):
    # f24 Lunacek bi-Rastrigin: min(sum (x_hat - mu0)^2, D + s sum (x_hat - mu1)^2)
    # + 10 (D - sum cos 2 pi z) + 1e4 f_pen + f_opt, x_hat = 2 sign(x_opt) x,
    # z = Q Lambda^100 R (x_hat - mu0), mu0 = 2.5, s = 1 - 1/(2 sqrt(D + 20) - 8.2),
    # mu1 = -sqrt((mu0^2 - 1)/s)
    mu0 = 2.5
    s = 1.0 - 0.5 / (math.sqrt(dim + 20.0) - 4.1)
    mu1 = -math.sqrt((mu0 * mu0 - 1.0) / s)
    pen = _penalty(x)
    xhat = (2.0 * x) * inst.sign
    z = _mv(inst.Q, _mv(inst.M, xhat - mu0))
    a = xhat - mu0
    b = xhat - mu1
    sphere = jnp.minimum(jnp.sum(a * a), 1.0 * dim + s * jnp.sum(b * b))
    return (sphere + 10.0 * (dim - jnp.sum(jnp.cos(2.0 * math.pi * z))) + 1.0e4 * pen) + inst.f_opt


_EVALUATORS = {1: _f1, 2: _f2, 3: _f3, 4: _f4, 5: _f5, 6: _f6, 7: _f7, 8: _f8, 9: _f9, 10: _f10,
               11: _f11, 12: _f12, 13: _f13, 14: _f14, 15: _f15, 16: _f16, 17: _f17, 18: _f17,
               19: _f19, 20: _f20, 21: _f21, 22: _f21, 23: _f23, 24: _f24}


# ----------------------------------------------------------------------------------------------
# Public evaluation


def evaluate(fid: int, x: Any, inst: Instance) -> jax.Array:
    """f_fid(x) of instance ``inst``, for one point ``x [dim]`` (pure JAX; jit and vmap freely).

    ``fid`` is static (checked on the host); ``inst`` is data (an :class:`Instance` of the same
    dimension, host or device arrays, cast to x's dtype). A non-float ``x`` becomes JAX's
    default float dtype. ValueError for a bad ``fid``, ``x`` not one point, or a dimension that
    is not the instance's.
    """
    fid = _check_fid(fid)
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    if x.ndim != 1 or x.shape[0] < 2:
        raise ValueError(f"x must be one point of shape [dim] with dim >= 2; got shape {x.shape}")
    if not isinstance(inst, Instance):
        raise ValueError(f"inst must be a bbob.Instance; got {type(inst).__name__}")
    dim = x.shape[0]
    if tuple(np.shape(inst.x_opt)) != (dim,):
        raise ValueError(f"x has {dim} dimensions but the instance has x_opt of shape "
                         f"{tuple(np.shape(inst.x_opt))}; accepted: an instance of dimension {dim}")
    data = Instance(*(jnp.asarray(leaf, dtype=x.dtype) for leaf in inst))
    consts = {k: jnp.asarray(v, dtype=x.dtype) for k, v in _constants(dim).items()}
    return _EVALUATORS[fid](x, data, dim, consts).astype(x.dtype)


def evaluate_batch(fid: int, xs: Any, inst: Instance) -> jax.Array:
    """f_fid of instance ``inst`` at every row of ``xs [n, dim]`` -> ``[n]`` (vmap of
    :func:`evaluate`)."""
    fid = _check_fid(fid)
    xs = jnp.asarray(xs)
    if xs.ndim != 2:
        raise ValueError(f"xs must have shape [n, dim]; got shape {xs.shape}")
    return jax.vmap(lambda x: evaluate(fid, x, inst))(xs)


@functools.lru_cache(maxsize=None)
def batch_evaluator(fid: int):
    """``jax.jit(lambda xs, inst: evaluate_batch(fid, xs, inst))``, one object per ``fid``: it
    compiles once per (dimension, batch size, dtype) and serves every instance."""
    fid = _check_fid(fid)

    def run(xs, inst):
        return evaluate_batch(fid, xs, inst)

    run.__name__ = f"bbob_f{fid}_batch"
    return jax.jit(run)


@functools.lru_cache(maxsize=None)
def fitness(fid: int):
    """The fitness ``(x, inst) -> f_fid(x)`` of :func:`problem`: one function object per
    ``fid``, so every problem of that function shares its compiled programs."""
    fid = _check_fid(fid)

    def run(x, inst):
        return evaluate(fid, x, inst)

    run.__name__ = f"bbob_f{fid:03d}"
    return run


def problem(fid: int, iid: int, dim: int, lower: Any = -5.0, upper: Any = 5.0,
            dtype: Any = None) -> Problem:
    """Instance ``iid`` of BBOB function ``fid`` in ``dim`` dimensions as a :class:`Problem`.

    The box is ``[lower, upper]`` (scalars or ``[dim]``; COCO's region of interest
    [-5, 5]^dim by default). ``data`` is the :class:`Instance` (x_opt and f_opt are
    ``problem.data.x_opt`` and ``problem.data.f_opt``); the fitness is :func:`fitness` of
    ``fid`` and the name ``bbob_f{fid:03d}_d{dim:02d}``, with ``optimum`` and ``argmin`` left
    None: a Problem's metadata is part of its pytree structure, so keeping the instance out
    of it makes every instance of one function and dimension the same structure and shapes
    (one compiled program). ``dtype`` None keeps host float64 arrays (cast later with
    ``Problem.with_dtype``); float32 or float64 casts now.
    """
    fid, iid, dim = _check_fid(fid), _check_iid(iid), _check_dim(dim)
    try:
        lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), (dim,)).copy()
        hi = np.broadcast_to(np.asarray(upper, dtype=np.float64), (dim,)).copy()
    except (TypeError, ValueError) as err:
        raise ValueError(f"lower and upper must be numbers or arrays of shape ({dim},); got "
                         f"{lower!r} and {upper!r}") from err
    lo, hi = validate_bounds(lo, hi)
    out = Problem(fitness=fitness(fid), lower=lo, upper=hi, name=f"bbob_f{fid:03d}_d{dim:02d}",
                  data=instance(fid, iid, dim))
    return out if dtype is None else out.with_dtype(dtype)


# ----------------------------------------------------------------------------------------------
# The suite form: every function of one dimension in one program (which one is data)


class SuiteData(NamedTuple):
    """The data of :func:`suite_fitness`: ``index``, the position of the function in the
    suite's ``fids`` (int32; a scalar that must stay unbatched, so the ``lax.switch`` picks
    one branch instead of computing all), and the instance in the suite layout
    (:func:`suite_instance`)."""

    index: Any
    instance: Instance


def suite_instance(fid: int, iid: int, dim: int, dtype: Any = np.float64) -> Instance:
    """:func:`instance` in the layout every function of ``dim`` shares: Gallagher's fields
    padded to :data:`SUITE_PEAKS` peaks, so the instances of all 24 functions stack.

    The padding leaves every value unchanged: a padded peak has height 0, so its term
    ``w_i exp(...)`` is 0 and the maximum over the peaks, which is positive, does not move; the
    other functions do not read these fields. :func:`suite_fitness` therefore gives
    :func:`evaluate`'s values bit for bit (tests/test_bbob.py).
    """
    inst = instance(fid, iid, dim, dtype)
    pad = SUITE_PEAKS - np.shape(inst.heights)[0]
    if pad == 0:
        return inst
    dt = inst.x_opt.dtype
    return inst._replace(peaks=np.concatenate([inst.peaks, np.zeros((pad, dim), dt)]),
                         scales=np.concatenate([inst.scales, np.zeros((pad, dim), dt)]),
                         heights=np.concatenate([inst.heights, np.zeros(pad, dt)]))


@functools.lru_cache(maxsize=None)
def suite_fitness(fids: tuple[int, ...]):
    """The fitness ``(x, SuiteData) -> f`` of the functions ``fids`` (one object per tuple):
    ``lax.switch(data.index, ...)`` over their evaluators, the instance as data. Under
    ``lax.map`` over functions and ``vmap`` over instances, trials and points (the index
    unbatched), each evaluation computes one function; under a ``vmap`` that batches the index,
    every branch would be computed and selected."""
    fids = tuple(_check_fid(f) for f in fids)
    if not fids or len(set(fids)) != len(fids):
        raise ValueError(f"fids must be distinct function numbers in 1..24; got {fids!r}")

    def branch(fid):
        def run(x, inst):
            dim = x.shape[0]
            consts = {k: jnp.asarray(v, dtype=x.dtype) for k, v in _constants(dim).items()}
            return _EVALUATORS[fid](x, inst, dim, consts).astype(x.dtype)
        return run

    branches = [branch(f) for f in fids]

    def run(x, data):
        inst = Instance(*(jnp.asarray(leaf, dtype=x.dtype) for leaf in data.instance))
        if len(branches) == 1:
            return branches[0](x, inst)
        return jax.lax.switch(jnp.asarray(data.index, jnp.int32), branches, x, inst)

    run.__name__ = "bbob_suite_" + "_".join(str(f) for f in fids)
    return run
