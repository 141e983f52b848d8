"""Pairing edge-sharing triangles into the slots of the nano processors (paper II-C).

A slot holds two triangles that share an edge, so the triangles' dual graph (one node per
triangle, one edge per shared mesh edge) is matched: a maximum matching leaves the fewest
triangles alone in a slot. Petersen's theorem promises a perfect matching for a closed
mesh whose dual graph is cubic and bridgeless; real meshes have borders and odd counts.

The matching is a greedy start (triangles with the fewest free neighbours first, the
Karp-Sipser rule, which is optimal on the forced choices) followed by Edmonds' augmenting
paths with blossom contraction from every triangle left alone, so the result is a maximum
matching. Each search touches only the part of the graph it explores, which on a mesh is
small, so tens of thousands of triangles pair in about a second. The result depends only
on the face order (no randomness).
"""

from collections import deque

import numpy as np

__all__ = ["pair_triangles", "dual_graph", "maximum_matching"]


def dual_graph(faces):
    """Neighbour lists of the dual graph: triangles ``i`` and ``j`` are adjacent when they
    share a mesh edge (two vertex indices). Lists are sorted; no self loops or repeats."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    n = len(faces)
    nbrs = [[] for _ in range(n)]
    if n == 0:
        return nbrs
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e.sort(axis=1)
    owner = np.tile(np.arange(n), 3)
    order = np.lexsort((owner, e[:, 1], e[:, 0]))
    e, owner = e[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    # runs of equal edges: every pair of distinct owners in a run is adjacent
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    ends = np.concatenate([starts[1:], [len(e)]])
    pairs = set()
    for s, t in zip(starts[ends - starts > 1], ends[ends - starts > 1]):
        run = sorted(set(owner[s:t].tolist()))
        for i in range(len(run)):
            for j in range(i + 1, len(run)):
                pairs.add((run[i], run[j]))
    for i, j in pairs:
        nbrs[i].append(j)
        nbrs[j].append(i)
    for lst in nbrs:
        lst.sort()
    return nbrs


def _greedy(nbrs):
    """A maximal matching: repeatedly match a free node with the fewest free neighbours
    to its free neighbour with the fewest free neighbours (ties: lower index)."""
    import heapq
    n = len(nbrs)
    mate = [-1] * n
    free_deg = [len(a) for a in nbrs]
    heap = [(free_deg[v], v) for v in range(n)]
    heapq.heapify(heap)
    while heap:
        d, v = heapq.heappop(heap)
        if mate[v] >= 0 or d != free_deg[v]:
            continue
        cand = [u for u in nbrs[v] if mate[u] < 0]
        if not cand:
            continue
        u = min(cand, key=lambda x: (free_deg[x], x))
        mate[v], mate[u] = u, v
        for w in (v, u):
            for x in nbrs[w]:
                if mate[x] < 0:
                    free_deg[x] -= 1
                    heapq.heappush(heap, (free_deg[x], x))
    return mate


def _augment_from(root, nbrs, mate, base, parent, label, touched):
    """One Edmonds search from the free node ``root``; augments ``mate`` and returns True
    when an augmenting path exists. ``base``, ``parent`` and ``label`` are scratch arrays
    that hold their neutral values outside the nodes listed in ``touched``."""

    members = {}                # base -> the touched nodes it stands for (contractions)

    def touch(v):
        if v not in members and base[v] == v:
            touched.append(v)
            members[v] = [v]

    def lca(a, b):
        seen = set()
        while True:
            a = base[a]
            seen.add(a)
            if mate[a] < 0:
                break
            a = parent[mate[a]]
        while True:
            b = base[b]
            if b in seen:
                return b
            b = parent[mate[b]]

    def mark_path(v, b, child, in_blossom):
        while base[v] != b:
            in_blossom.add(base[v])
            in_blossom.add(base[mate[v]])
            parent[v] = child
            child = mate[v]
            v = parent[mate[v]]

    touch(root)
    label[root] = 1            # 1: even (outer), 2: odd (inner)
    queue = deque([root])
    while queue:
        v = queue.popleft()
        for u in nbrs[v]:
            if base[v] == base[u] or mate[v] == u:
                continue
            touch(u)
            if u == root or (mate[u] >= 0 and parent[mate[u]] != -1):
                # an odd cycle: contract the blossom onto its base
                b = lca(v, u)
                in_blossom = set()
                mark_path(v, b, u, in_blossom)
                mark_path(u, b, v, in_blossom)
                for x in in_blossom:
                    if x == b or x not in members:
                        continue
                    group = members.pop(x)
                    members[b].extend(group)
                    for w in group:
                        base[w] = b
                        if label[w] != 1:
                            label[w] = 1
                            queue.append(w)
            elif parent[u] == -1:
                parent[u] = v
                label[u] = 2
                if mate[u] < 0:
                    # augment along the alternating path ending at u
                    while u >= 0:
                        pv = parent[u]
                        nxt = mate[pv]
                        mate[u], mate[pv] = pv, u
                        u = nxt
                    return True
                w = mate[u]
                touch(w)
                label[w] = 1
                queue.append(w)
    return False


def maximum_matching(nbrs):
    """A maximum-cardinality matching of the graph ``nbrs`` (neighbour lists): ``mate[v]``
    is v's partner or -1."""
    n = len(nbrs)
    mate = _greedy(nbrs)
    base = list(range(n))
    parent = [-1] * n
    label = [0] * n
    for root in range(n):
        if mate[root] >= 0:
            continue
        touched = []
        _augment_from(root, nbrs, mate, base, parent, label, touched)
        for v in touched:
            base[v], parent[v], label[v] = v, -1, 0
    return mate


def pair_triangles(faces):
    """Pair edge-sharing triangles by a maximum matching on the dual graph.

    Returns a list of slots, each ``((ia, ib, ic, id), (t1, t2))``: vertex indices of
    ``A, B, C, D`` and the two face ids (``t2 = -1`` for a lone triangle, then ``D = C``).
    Triangle 1 keeps its winding as ``(A, B, C)``; triangle 2 is stored as ``(C, B, D)``.
    Slots are in the order of their first face.
    """
    faces = np.asarray(faces)
    mate = maximum_matching(dual_graph(faces))
    slots = []
    flist = faces.tolist()
    for fi in range(len(flist)):
        fj = mate[fi]
        if 0 <= fj < fi:
            continue
        f1 = flist[fi]
        if fj < 0:
            a, b, c = f1
            slots.append(((a, b, c, c), (fi, -1)))
            continue
        f2 = set(flist[fj])
        shared = [v for v in f1 if v in f2]
        # rotate triangle 1 so that the shared edge is (B, C)
        for k in range(3):
            a, b, c = f1[k], f1[(k + 1) % 3], f1[(k + 2) % 3]
            if b in shared and c in shared:
                break
        (d,) = [v for v in flist[fj] if v not in (b, c)] or [c]
        slots.append(((a, b, c, d), (fi, fj)))
    return slots
