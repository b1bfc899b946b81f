"""Skeleton graphs for the discriminator: hop distances, k-hop kernels, and coarsening by
maximal independent vertex sets (graph pooling as in the paper's GCN discriminator)."""
import numpy as np

from .skeleton import EDGES, NUM_JOINTS


def adjacency(num_nodes, edges):
    a = np.zeros((num_nodes, num_nodes), dtype=np.int64)
    for i, j in edges:
        a[i, j] = a[j, i] = 1
    return a


def hop_distance(adj):
    """All-pairs shortest-path hop counts (inf where unreachable)."""
    n = len(adj)
    dist = np.full((n, n), np.inf)
    np.fill_diagonal(dist, 0)
    reach = np.eye(n, dtype=bool)
    step = np.eye(n, dtype=bool)
    a = adj.astype(bool)
    for d in range(1, n):
        step = (step.astype(np.int64) @ a.astype(np.int64)) > 0
        new = step & ~reach
        if not new.any():
            break
        dist[new] = d
        reach |= new
    return dist


def maximal_independent_set(adj):
    """Greedy MIS: visit vertices by descending degree (ties: lower index), keep a vertex unless a
    kept neighbour blocks it. Hubs survive, so the coarse graph stays centred on the torso."""
    degree = adj.sum(1)
    order = sorted(range(len(adj)), key=lambda v: (-degree[v], v))
    kept, blocked = [], set()
    for v in order:
        if v not in blocked:
            kept.append(v)
            blocked.add(v)
            blocked.update(np.nonzero(adj[v])[0].tolist())
    return sorted(kept)


def coarsen(adj, kept, max_hops=3):
    """Coarse graph on `kept` vertices: joined when at most `max_hops` apart in the fine graph."""
    dist = hop_distance(adj)
    k = len(kept)
    coarse = np.zeros((k, k), dtype=np.int64)
    for a in range(k):
        for b in range(k):
            if a != b and dist[kept[a], kept[b]] <= max_hops:
                coarse[a, b] = 1
    return coarse


def hop_kernel(adj, out_nodes, num_hops=2):
    """A[k, w, v] = 1 where fine vertex v is exactly k hops from output vertex out_nodes[w],
    normalised per slice by sqrt(row count * column count) (symmetric degree normalisation)."""
    dist = hop_distance(adj)
    a = np.zeros((num_hops, len(out_nodes), len(adj)), dtype=np.float64)
    for k in range(num_hops):
        a[k] = dist[out_nodes] == k
        rows = a[k].sum(1, keepdims=True)
        cols = a[k].sum(0, keepdims=True)
        denom = np.sqrt(np.maximum(rows, 1) * np.maximum(cols, 1))
        a[k] = a[k] / denom
    return a.astype(np.float32)


def ntu_pyramid(levels=4):
    """[(adjacency, kept indices into the previous level)] from NTU-25 down; level 0 keeps all."""
    adj = adjacency(NUM_JOINTS, EDGES)
    pyramid = [(adj, list(range(NUM_JOINTS)))]
    for _ in range(levels - 1):
        if len(adj) == 1:
            break
        kept = maximal_independent_set(adj)
        adj = coarsen(adj, kept)
        pyramid.append((adj, kept))
    return pyramid
