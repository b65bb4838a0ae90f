"""Batches over local devices: pad a batch to a multiple of the device count and shard its leading axis."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def mesh() -> Mesh:
    return Mesh(jax.devices(), ("batch",))


def pad_to_devices(tree, multiple: int | None = None):
    """Repeat the last element so the leading axis divides by the device count. Returns (tree, n)."""
    multiple = multiple or jax.device_count()
    n = jax.tree.leaves(tree)[0].shape[0]
    pad = (-n) % multiple
    if pad:
        tree = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), tree)
    return tree, n


def shard(tree):
    """Place a batch pytree on all local devices, split along the leading axis."""
    sharding = NamedSharding(mesh(), PartitionSpec("batch"))
    return jax.device_put(tree, sharding)
