"""Searches split into independent parts ("shards") that run in parallel and merge deterministically.

A search's budget (``n`` cases) is divided among ``k`` shards (:func:`shard_sizes`, sizes differing
by at most one, larger first); shard ``i`` runs its own seeded search (:func:`shard_seed`: a
32-bit seed derived from the search's seed and the shard's path, distinct per shard). ``k`` is a
function of the budget only (:func:`default_shards`) or given by the caller — never of the number
of workers — so the merged result is the same on one process, a pool or a Dask cluster. The
merge (in falsify / explore) goes through the shards in order and, within a shard, through its
cases in order; a worst case is replaced only by a strictly worse one (the first wins a tie).

Shards run through a ``map_fn(fn, jobs) -> list`` (the built-in ``map`` semantics: results in
job order, an exception when a job fails): :func:`serial_map` in this process by default, or an
executor's ``mapper`` (verification.pipeline.executor) on a pool or a cluster.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

MapFn = Callable[[Callable, Iterable], list]


def serial_map(fn: Callable, jobs: Iterable) -> list:
    """The default ``map_fn``: every job in this process, in order."""
    return [fn(j) for j in jobs]


def default_shards(n: int, per_shard: int, max_shards: int = 256) -> int:
    """Shards for a budget of ``n`` cases: ceil(n / per_shard), at least 1, at most ``max_shards``."""
    return max(1, min(max_shards, math.ceil(n / per_shard)))


def shard_sizes(n: int, k: int) -> list[int]:
    """``n`` cases over ``k`` shards (``k`` <= ``n``): sizes n // k, the first n % k one larger."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"shard_sizes: n = {n!r}; expected an integer >= 1")
    if not (isinstance(k, int) and 1 <= k <= n):
        raise ValueError(f"shard_sizes: {k!r} shards for {n} cases; expected 1 <= shards <= cases")
    return [n // k + (i < n % k) for i in range(k)]


def shard_seed(seed: int | None, *path: int) -> int | None:
    """The seed of one shard: the first 32-bit word of ``numpy.random.SeedSequence([seed, *path])``
    (distinct shards get unrelated seeds; None: no seed, the search's own randomness)."""
    if seed is None:
        return None
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r}; expected an integer >= 0 or None")
    return int(np.random.SeedSequence([seed, *path]).generate_state(1, dtype=np.uint32)[0])


def check_shards(shards: int | None, n: int, per_shard: int, what: str = "--shards") -> int:
    """``shards`` (None: :func:`default_shards`) checked against the budget ``n``."""
    if shards is None:
        return min(n, default_shards(n, per_shard))
    if not isinstance(shards, int) or isinstance(shards, bool) or not 1 <= shards <= n:
        raise ValueError(f"{what} = {shards!r}; expected an integer in [1, {n}] (at most one shard per case)")
    return shards
