"""The trial axis over every JAX device: a 1-D ``Mesh`` and ``NamedSharding`` of the keys.

Every batched runner of jiwoa (:func:`jiwoa.run_trials`, the experiment cells and arms, the
path planners) computes ``num_trials`` independent trials as one vmapped program whose only
per-trial input is the trial keys ``fold_in(key, i)``. :func:`jiwoa.keys.sharded_trial_keys`
builds those keys for a trial count padded up to a multiple of the number of devices
(:func:`padded_count`; the padding trials are trials ``num_trials .. padded - 1`` of the same
stream, computed and then dropped) and :func:`place_rows` places them with
``NamedSharding(Mesh(devices, ("trials",)), P("trials"))``. ``jax.jit`` then
partitions the whole program along the trial axis (GSPMD): each device runs its block of
trials, and the other inputs (problem, params) are replicated. :func:`take` drops the
padding and brings the result to the host.

A trial's numbers depend only on its key, never on which device ran it or on how many trials
ran beside it, so results on 1 and on N devices agree (to the rounding of XLA's code for the
block shape; ``tests/test_sharding.py`` runs 4 host devices in a subprocess and finds them
bit-identical on this machine).

Devices: all of ``jax.devices()`` by default (every local GPU, or the
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` CPU devices). ``JIWOA_DEVICES=K`` uses
the first K; ``JIWOA_DEVICES=1`` turns sharding off. On several hosts, call
``jax.distributed.initialize()`` before anything else: ``jax.devices()`` is then the global
list, every process builds the same keys (they are a function of the seed), each holds the
blocks of its own devices (``jax.make_array_from_callback``), and :func:`take` gathers the
result on every process.

A leaf of the house: it imports nothing from jiwoa.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["TRIALS", "trial_devices", "trial_mesh", "padded_count", "place_rows", "take"]

TRIALS = "trials"


def trial_devices(devices: Sequence[Any] | None = None) -> list:
    """The devices the trial axis is split over (see the module docstring)."""
    if devices is not None:
        devices = list(devices)
        if not devices:
            raise ValueError("devices must name at least one device")
        return devices
    devices = jax.devices()
    limit = os.environ.get("JIWOA_DEVICES")
    if limit:
        try:
            k = int(limit)
        except ValueError:
            raise ValueError(f"JIWOA_DEVICES must be a positive integer; got {limit!r}") from None
        if not 1 <= k:
            raise ValueError(f"JIWOA_DEVICES must be a positive integer; got {limit!r}")
        devices = devices[:k]
    return list(devices)


def trial_mesh(devices: Sequence[Any] | None = None) -> Mesh:
    """A 1-D mesh with axis ``"trials"`` over :func:`trial_devices`."""
    return Mesh(np.asarray(trial_devices(devices), dtype=object), (TRIALS,))


def padded_count(num_trials: int, num_devices: int) -> int:
    """``num_trials`` rounded up to a multiple of ``num_devices``."""
    return -(-int(num_trials) // int(num_devices)) * int(num_devices)


def place_rows(data: np.ndarray, devices: Sequence[Any] | None = None) -> jax.Array:
    """A host array split along its leading axis over the devices (``P("trials")``).

    ``data.shape[0]`` must be a multiple of the device count (:func:`padded_count`). Each
    process places the blocks of its own devices (``jax.make_array_from_callback``).
    """
    mesh = trial_mesh(devices)
    if data.shape[0] % mesh.size:
        raise ValueError(f"the leading axis ({data.shape[0]}) must be a multiple of the "
                         f"device count ({mesh.size}); pad it with padded_count")
    spec = PartitionSpec(TRIALS, *([None] * (data.ndim - 1)))
    return jax.make_array_from_callback(data.shape, NamedSharding(mesh, spec),
                                        lambda index: data[index])


def _host(x):
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return x


def take(tree: Any, num_trials: int, axis: int = 0) -> Any:
    """Drop the padding trials (``axis`` is the trial axis of every leaf) and gather leaves
    that span several hosts; single-host arrays stay JAX arrays."""
    def one(x):
        x = _host(x)
        if np.shape(x)[axis] == num_trials:
            return x
        index = (slice(None),) * axis + (slice(0, num_trials),)
        return x[index]
    return jax.tree_util.tree_map(one, tree)
