"""Rotated variants F1r..F6r (the centre-bias study): f_r(x) = f(Q (x - o) + x*) with a fixed
orthogonal Q and the shifted optimum o; checked against the NumPy oracle of every base function."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa import problems
from jiwoa.problems import functions
from tests.reference import functions_np as ref

ROTATED = problems.ROTATED_FUNCTIONS


@pytest.mark.parametrize("name", ROTATED)
def test_rotation_is_orthogonal_seeded_and_not_a_permutation(name):
    p = problems.get(name)
    q = functions.rotation_matrix(p.num_dims, int(name[1:-1]))
    np.testing.assert_allclose(q @ q.T, np.eye(p.num_dims), atol=1e-12)
    np.testing.assert_array_equal(q, functions.rotation_matrix(p.num_dims, int(name[1:-1])))
    assert np.max(np.abs(q)) < 0.9          # couples the coordinates
    assert problems.base_of(name) == name[:-1]


@pytest.mark.parametrize("name", ROTATED)
def test_rotated_matches_the_numpy_oracle_and_keeps_the_optimum(name):
    p = problems.get(name)
    base = name[:-1]
    f, _, low, high, f_star, x_star = ref.TABLE[base]
    q = functions.rotation_matrix(p.num_dims, int(base[1:]))
    o = np.asarray(p.argmin, np.float64)
    np.testing.assert_array_equal(o, np.asarray(problems.get(base + "s").argmin))
    rng = np.random.default_rng(7)
    x = np.concatenate([o[None], rng.uniform(low, high, (6, p.num_dims))])
    want = np.array([f((q @ (xi - o)) + np.asarray(x_star)) for xi in x])
    with jax.enable_x64(True):
        got = np.asarray(jax.vmap(p.fitness)(jnp.asarray(x, jnp.float64)))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    assert abs(got[0] - f_star) < 1e-9 and p.optimum == f_star
    assert np.all(got[1:] > f_star)


def test_rotated_names_are_known_but_not_in_the_default_list():
    assert problems.names() == problems.PAPER_FUNCTIONS + problems.SHIFTED_FUNCTIONS
    assert problems.names(rotated=True)[-6:] == ROTATED
    with pytest.raises(ValueError, match="unknown problem"):
        problems.get("F7r")
