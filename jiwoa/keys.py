"""Trial keys: the seed of every batched run, and the limits on a batch.

Trial ``i`` of a batch runs with ``fold_in(key, i)``, so its numbers do not depend on how many
trials run beside it or on which device runs it. :func:`trial_keys` builds those keys on the
host (NumPy Threefry-2x32, the same bits as ``jax.random.fold_in``; no program is compiled for
a new trial count); :func:`sharded_trial_keys` pads them to a multiple of the device count and
places them over the devices (:mod:`jiwoa.sharding`).

Below :mod:`jiwoa.core` in the house: it imports only :mod:`jiwoa.ops.random` and
:mod:`jiwoa.sharding`, both leaves.
"""

from __future__ import annotations

import numbers
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import sharding
from jiwoa.ops.random import threefry2x32

__all__ = ["MAX_TRIALS", "is_int", "as_key", "check_num_trials", "trial_key_data",
           "trial_keys", "sharded_trial_keys"]

MAX_TRIALS = 1_000_000      # trials per batched call (optimisers and planners alike)


def is_int(value: Any) -> bool:
    """True for Python and NumPy integers, False for bools and everything else."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def as_key(key_or_seed: Any) -> jax.Array:
    """A typed threefry key from an int seed, a typed key, or a legacy uint32[2] key."""
    if isinstance(key_or_seed, jax.Array) and jnp.issubdtype(key_or_seed.dtype,
                                                             jax.dtypes.prng_key):
        return key_or_seed
    if is_int(key_or_seed) or isinstance(key_or_seed, np.integer):
        seed = int(key_or_seed)
        if not -(2**63) <= seed < 2**64:
            raise ValueError(f"seed must fit in 64 bits; got {seed}")
        if jax.config.jax_default_prng_impl != "threefry2x32" or not 0 <= seed < 2**31:
            return jax.random.key(seed)
        # jax.random.key(seed) for threefry and a seed in [0, 2**31): key data (0, seed) in
        # either precision mode (tested equal), built on the host instead of by a program
        return jax.random.wrap_key_data(jax.device_put(
            np.asarray([0, seed], dtype=np.uint32)))
    if isinstance(key_or_seed, (jax.Array, np.ndarray)) and key_or_seed.dtype == np.uint32 \
            and key_or_seed.shape == (2,):
        return jax.random.wrap_key_data(jnp.asarray(key_or_seed))
    raise TypeError(
        "key must be an int seed, a jax.random.key or a legacy uint32[2] key; got "
        f"{type(key_or_seed).__name__} {key_or_seed!r}"
    )


def check_num_trials(num_trials: Any) -> int:
    """ValueError naming the range unless ``num_trials`` is an integer in [1, MAX_TRIALS]."""
    if not is_int(num_trials) or not 1 <= num_trials <= MAX_TRIALS:
        raise ValueError(f"num_trials must be an integer in [1, {MAX_TRIALS}] (>= 1); got "
                         f"{num_trials!r}")
    return int(num_trials)


def trial_key_data(key_or_seed: Any, num_trials: int) -> np.ndarray:
    """Raw key data ``uint32[num_trials, 2]`` of trials ``0..num_trials-1``: row ``i`` is
    ``key_data(fold_in(key, i))``, computed on the host.

    ``jax.random.fold_in(key, i)`` for a threefry key is the Threefry-2x32 hash of the counter
    ``(0, i)`` under the key; evaluating it in NumPy gives the same bits (tested against
    ``jax.random.fold_in``) without compiling a program for every trial count.
    """
    check_num_trials(num_trials)
    return _fold_on_host(as_key(key_or_seed), num_trials)


def _fold_on_host(key: jax.Array, num_trials: int) -> np.ndarray:
    if str(jax.random.key_impl(key)) != "threefry2x32" or key.shape:
        keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(
            key, jnp.arange(num_trials, dtype=jnp.uint32))
        return np.asarray(jax.random.key_data(keys))
    k1, k2 = (np.uint32(v) for v in np.asarray(jax.random.key_data(key), dtype=np.uint32))
    counter = np.arange(num_trials, dtype=np.uint32)
    with np.errstate(over="ignore"):
        y1, y2 = threefry2x32(k1, k2, np.zeros_like(counter), counter, uint=np.uint32)
    return np.stack([y1, y2], axis=1)


def trial_keys(key_or_seed: Any, num_trials: int) -> jax.Array:
    """Keys of trials ``0..num_trials-1``: trial ``i`` gets ``fold_in(key, i)`` (one device,
    unpadded)."""
    check_num_trials(num_trials)
    key = as_key(key_or_seed)
    return jax.random.wrap_key_data(jax.device_put(_fold_on_host(key, num_trials)),
                                    impl=jax.random.key_impl(key))


def sharded_trial_keys(key_or_seed: Any, num_trials: int,
                       devices: Sequence[Any] | None = None) -> jax.Array:
    """Keys of trials ``0 .. padded - 1`` (``fold_in(key, i)``), split over the devices.

    ``padded = sharding.padded_count(num_trials, len(devices))``: the padding trials are
    trials ``num_trials .. padded - 1`` of the same stream, computed and then dropped by
    :func:`jiwoa.sharding.take`. With one device this is exactly :func:`trial_keys`.
    """
    devices = sharding.trial_devices(devices)
    if len(devices) == 1:
        return trial_keys(key_or_seed, num_trials)   # (validates num_trials and the key)
    padded = sharding.padded_count(check_num_trials(num_trials), len(devices))
    key = as_key(key_or_seed)
    data = _fold_on_host(key, padded)                # host NumPy, no device round trip
    return jax.random.wrap_key_data(sharding.place_rows(data, devices),
                                    impl=jax.random.key_impl(key))
