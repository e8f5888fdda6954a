"""Separation of sampled fleet motion: pairwise distances, violations, nearest neighbours.

Positions are arrays of shape (K, M, 3) in [m] (K samples of M drones, any common frame).
Distances are computed in chunks of samples so that long flights of many drones stay within
`CHUNK_BYTES` of memory. Only numpy: the planner's tests and benchmarks use these without
loading the ground station or matplotlib.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

VIOLATION_TOLERANCE = 1e-6
"""[m] A pair-sample counts as a violation when closer than delta by more than this: a pair that
rests exactly at delta (or one float step below it) is not one (the planner's certificate has
the same slack, planner/safety/continuous.py CERTIFICATE_TOLERANCE)."""

CHUNK_BYTES = 32 * 1024 * 1024
"""Memory bound of one chunk of pairwise distances (M=24, K=20000 is about 130 MB at once)."""


def check_positions(positions: npt.ArrayLike) -> Array:
    """`positions` as a float array of shape (K, M, 3); ValueError naming the shape otherwise."""
    array = np.asarray(positions, dtype=float)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"positions must have shape (K, M, 3), got {array.shape}")
    return array


def _pair_distance_chunks(positions: Array) -> Iterator[tuple[slice, Array]]:
    """Yield (samples, distances) with distances (k, P) for the P = M(M-1)/2 pairs i < j."""
    count, size, _ = positions.shape
    i, j = np.triu_indices(size, k=1)
    per_sample = max(1, i.size * 3 * 8)
    step = max(1, CHUNK_BYTES // per_sample)
    for begin in range(0, count, step):
        chunk = positions[begin : begin + step]
        diff = chunk[:, i, :] - chunk[:, j, :]
        yield slice(begin, begin + chunk.shape[0]), np.sqrt(np.einsum("kpc,kpc->kp", diff, diff))


def min_pairwise_distance(positions: npt.ArrayLike) -> Array:
    """Smallest distance between two drones at each sample.

    Args:
        positions: Shape (K, M, 3) [m].

    Returns:
        Shape (K,) [m]; inf everywhere when M < 2.
    """
    array = check_positions(positions)
    result = np.full(array.shape[0], np.inf)
    if array.shape[1] < 2:
        return result
    for samples, distances in _pair_distance_chunks(array):
        result[samples] = distances.min(axis=1)
    return result


def count_violations(
    positions: npt.ArrayLike, delta: float, tolerance: float = VIOLATION_TOLERANCE
) -> int:
    """Number of (pair, sample) combinations closer than delta [m] by more than `tolerance`."""
    array = check_positions(positions)
    if array.shape[1] < 2:
        return 0
    limit = delta - tolerance
    return int(sum(int(np.count_nonzero(d < limit)) for _, d in _pair_distance_chunks(array)))


def min_separation_between_samples(positions: npt.ArrayLike) -> float:
    """Smallest distance [m] between two drones over the whole motion, the motion between two
    samples taken as the straight segment between them (each pair's relative motion is then a
    segment, and its distance from the origin exact): the same continuous-time grid for every
    flight, whatever its graph (two drones flying through each other between 100 Hz samples
    report 0, not the 2 cm of the nearest sample). inf for fewer than two drones.

    Args:
        positions: Shape (K, M, 3) [m].
    """
    array = check_positions(positions)
    count, size, _ = array.shape
    if size < 2 or count == 0:
        return float("inf")
    i, j = np.triu_indices(size, k=1)
    step = max(1, CHUNK_BYTES // max(1, i.size * 3 * 8 * 3))
    best = float("inf")
    for begin in range(0, max(count - 1, 1), step):
        chunk = array[begin : begin + step + 1]
        d = chunk[:, i, :] - chunk[:, j, :]  # (k + 1, P, 3)
        if chunk.shape[0] == 1:
            return float(np.sqrt(np.einsum("kpc,kpc->kp", d, d)).min())
        a, b = d[:-1], d[1:]
        e = b - a
        ee = np.einsum("kpc,kpc->kp", e, e)
        s = np.clip(-np.einsum("kpc,kpc->kp", a, e) / np.maximum(ee, 1e-300), 0.0, 1.0)
        closest = a + s[..., None] * e
        best = min(best, float(np.sqrt(np.einsum("kpc,kpc->kp", closest, closest)).min()))
    return best


def nearest_neighbour_distance(positions: npt.ArrayLike) -> Array:
    """Distance from each drone to its closest other drone, shape (K, M) [m] (inf if M < 2)."""
    array = check_positions(positions)
    count, size, _ = array.shape
    result = np.full((count, size), np.inf)
    if size < 2:
        return result
    i, j = np.triu_indices(size, k=1)
    # Each chunk's pair distances scattered into (k, M, M) matrices (inf on the diagonal), so
    # every drone's nearest neighbour is one row minimum: O(K M^2), not a scan of the pairs
    # per drone (O(M^3) per chunk). The matrix is smaller than the chunk's differences.
    for samples, distances in _pair_distance_chunks(array):
        matrix = np.full((distances.shape[0], size, size), np.inf)
        matrix[:, i, j] = distances
        matrix[:, j, i] = distances
        result[samples] = matrix.min(axis=2)
    return result


def closest_pairs(positions: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], Array]:
    """The closest pair of drones at each sample and their distance.

    Rows of NaN (a drone without a position) never make a pair.

    Args:
        positions: Shape (K, M, 3) [m].

    Returns:
        pairs: Shape (K, 2), the pair (i < j) at each sample; (-1, -1) where fewer than two
            drones have a position.
        distances: Shape (K,) [m], inf where there is no pair.
    """
    array = check_positions(positions)
    count, size, _ = array.shape
    pairs = np.full((count, 2), -1, dtype=np.int64)
    result = np.full(count, np.inf)
    if size < 2:
        return pairs, result
    i, j = np.triu_indices(size, k=1)
    for samples, distances in _pair_distance_chunks(array):
        distances = np.where(np.isnan(distances), np.inf, distances)
        best = distances.argmin(axis=1)
        found = np.isfinite(distances[np.arange(len(best)), best])
        rows = np.arange(samples.start, samples.stop)[found]
        pairs[rows, 0], pairs[rows, 1] = i[best[found]], j[best[found]]
        result[rows] = distances[found, best[found]]
    return pairs, result
