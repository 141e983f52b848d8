"""Pairing edge-sharing triangles into the slots of the nano processors (paper II-C)."""

import numpy as np

__all__ = ["pair_triangles"]


def pair_triangles(faces):
    """Pair edge-sharing triangles by a maximum matching on the dual graph.

    Returns a list of slots, each ``((ia, ib, ic, id), (t1, t2))``: vertex indices of
    ``A, B, C, D`` and the two face ids (``t2 = -1`` for a lone triangle, then ``D = C``).
    Triangle 1 keeps its winding as ``(A, B, C)``; triangle 2 is stored as ``(C, B, D)``.
    """
    import networkx as nx
    faces = np.asarray(faces)
    edge_faces = {}
    for fi, (a, b, c) in enumerate(faces.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_faces.setdefault((min(u, v), max(u, v)), []).append(fi)
    graph = nx.Graph()
    graph.add_nodes_from(range(len(faces)))
    for fs in edge_faces.values():
        for i in range(len(fs)):
            for j in range(i + 1, len(fs)):
                if fs[i] != fs[j]:
                    graph.add_edge(fs[i], fs[j])
    matching = nx.max_weight_matching(graph, maxcardinality=True)
    partner = {}
    for u, v in matching:
        partner[u], partner[v] = v, u
    slots = []
    for fi in range(len(faces)):
        if fi in partner and partner[fi] < fi:
            continue
        f1 = faces[fi].tolist()
        if fi not in partner:
            a, b, c = f1
            slots.append(((a, b, c, c), (fi, -1)))
            continue
        fj = partner[fi]
        f2 = set(faces[fj].tolist())
        shared = [v for v in f1 if v in f2]
        # rotate triangle 1 so that the shared edge is (B, C)
        for k in range(3):
            a, b, c = f1[k], f1[(k + 1) % 3], f1[(k + 2) % 3]
            if b in shared and c in shared:
                break
        (d,) = [v for v in faces[fj].tolist() if v not in (b, c)] or [c]
        slots.append(((a, b, c, d), (fi, fj)))
    return slots
