"""Point location for the explicit law: a binary search tree over the regions' hyperplanes."""

from __future__ import annotations

import numpy as np

from .law import _TOL

__all__ = ["build_search_tree", "build_tree", "locate_python", "tree_cost", "region_vertices",
           "SIDE_TOLERANCE"]

#: A region goes to the side of a node's hyperplane that any of its vertices reaches within
#: this distance (the rows have unit norm): wider than the containment tolerance of the
#: evaluation (1e-9), so that every point a region accepts is in a leaf that lists it.
SIDE_TOLERANCE = 1e-7


def region_vertices(A, b, lower, upper) -> np.ndarray:
    r"""Vertices of :math:`\{\theta : A\theta \le b\} \cap [\text{lower}, \text{upper}]`
    (Qhull by polarity from a Chebyshev centre); for a region Qhull cannot handle, the
    vertices of its bounding box (computed by LP), which contain it: the tree then keeps it
    on both sides of more hyperplanes, never fewer."""
    from .mpqp import _bounding_box, _box_vertices, _prune

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    res = _prune(np.asarray(A, float), np.asarray(b, float), lower, upper)
    if res is not None and res[4] is not None:
        return np.asarray(res[4])

    class _R:                                       # what _bounding_box reads
        pass
    r = _R()
    r.A, r.b = np.asarray(A, float), np.asarray(b, float)
    lo, hi = _bounding_box(r, lower, upper)
    return _box_vertices(lo, hi)


def build_search_tree(regions, lower, upper, *, candidates: int = 96, max_depth: int = 64,
                      seed: int = 0) -> dict:
    r"""A binary search tree over the regions' facets (Tondel, Johansen and Bemporad, 2003).

    Node :math:`k` holds a hyperplane :math:`a_k^T\theta \le b_k` (``node_normal``,
    ``node_split``): points on or below it go to ``node_left``, the others to ``node_right``.
    A region goes to each side that one of its vertices reaches (within
    :data:`SIDE_TOLERANCE`), so the regions of a leaf are all those that meet its cell, and a
    point is located by one walk and a test of the leaf's regions, in order of horizon. At each
    node the hyperplane is the facet, among ``candidates`` drawn (seeded) from the facets of its
    regions, that minimises the larger side (counted in rows to test, so that the worst leaf is
    cheap, not merely small); a node whose best facet separates nothing is a
    leaf. ``node_dim`` is -1 at a leaf (``node_left .. node_right`` then index ``leaf_items``)
    and 0 otherwise. Children come after their parent, so a walk ends within the number of
    nodes; :func:`tree_cost` gives the exact worst case.

    Returns
    -------
    dict
        ``node_dim``, ``node_normal`` (nodes x p), ``node_split``, ``node_left``,
        ``node_right``, ``leaf_items``.
    """
    p = len(lower)
    rng = np.random.default_rng(seed)
    horizon = np.array([r.horizon for r in regions], dtype=float)
    verts = [region_vertices(r.A, r.b, lower, upper) for r in regions]
    counts = np.array([len(v) for v in verts], dtype=np.int64)
    V = np.vstack(verts) if verts else np.zeros((0, p))
    first = np.r_[0, np.cumsum(counts)[:-1]] if len(counts) else np.zeros(0, dtype=np.int64)
    facets = [(np.asarray(r.A, float), np.asarray(r.b, float)) for r in regions]
    weight = np.array([len(r.b) + 1 for r in regions], dtype=float)
    order = np.lexsort((np.arange(len(regions)), horizon))    # by horizon, then index
    rank = np.empty(len(regions), dtype=np.int64)
    rank[order] = np.arange(len(regions))

    normals, splits, dims, lefts, rights, items = [], [], [], [], [], []

    def new_node():
        normals.append(np.zeros(p))
        splits.append(0.0)
        dims.append(-1)
        lefts.append(0)
        rights.append(0)
        return len(dims) - 1

    def leaf(me, ids):
        ids = sorted(ids, key=lambda i: rank[i])
        lefts[me], rights[me] = len(items), len(items) + len(ids)
        items.extend(ids)

    def sides(ids, Hn, hb):
        """(left, right) masks: region i x candidate j."""
        idx = np.concatenate([np.arange(first[i], first[i] + counts[i]) for i in ids])
        M = V[idx] @ Hn.T - hb                                   # (vertices, candidates)
        starts = np.r_[0, np.cumsum(counts[ids])[:-1]]
        lo = np.minimum.reduceat(M, starts, axis=0)
        hi = np.maximum.reduceat(M, starts, axis=0)
        return lo <= SIDE_TOLERANCE, hi >= -SIDE_TOLERANCE

    # iterative depth-first build (pre-order: children after their parent)
    root = new_node()
    stack = [(root, list(range(len(regions))), 0)]
    while stack:
        me, ids, depth = stack.pop()
        if len(ids) <= 1 or depth >= max_depth:
            leaf(me, ids)
            continue
        pool_A = np.vstack([facets[i][0] for i in ids if len(facets[i][1])] or [np.zeros((0, p))])
        pool_b = np.concatenate([facets[i][1] for i in ids if len(facets[i][1])] or [np.zeros(0)])
        if len(pool_b) == 0:
            leaf(me, ids)
            continue
        pick = rng.choice(len(pool_b), size=min(candidates, len(pool_b)), replace=False)
        Hn, hb = pool_A[pick], pool_b[pick]
        L, R = sides(ids, Hn, hb)
        w = weight[ids][:, None]                         # rows tested in a leaf per region
        nl, nr = (L * w).sum(axis=0), (R * w).sum(axis=0)
        worst = np.maximum(nl, nr)
        j = int(np.lexsort((nl + nr, worst))[0])
        if worst[j] >= weight[ids].sum():
            leaf(me, ids)
            continue
        ids_arr = np.asarray(ids)
        left_ids = ids_arr[L[:, j]].tolist()
        right_ids = ids_arr[R[:, j]].tolist()
        dims[me], normals[me], splits[me] = 0, Hn[j].copy(), float(hb[j])
        li, ri = new_node(), new_node()
        lefts[me], rights[me] = li, ri
        stack.append((ri, right_ids, depth + 1))
        stack.append((li, left_ids, depth + 1))
    return {"node_dim": np.array(dims, dtype=np.int64),
            "node_normal": np.array(normals).reshape(-1, p),
            "node_split": np.array(splits, dtype=float),
            "node_left": np.array(lefts, dtype=np.int64),
            "node_right": np.array(rights, dtype=np.int64),
            "leaf_items": np.array(items, dtype=np.int64)}


def tree_cost(tree: dict, rows_per_region) -> dict:
    """The exact worst case of a walk: over all leaves, the depth (one dot product each) plus
    the rows of the leaf's regions (one dot product each, all tested when none contains the
    point); and the median over leaves, the number of leaves and the largest leaf."""
    nd, L, R, items = (np.asarray(tree[k]) for k in ("node_dim", "node_left", "node_right",
                                                     "leaf_items"))
    rows = np.asarray(rows_per_region)
    depth = np.zeros(len(nd), dtype=np.int64)
    costs, sizes, depths = [], [], []
    for k in range(len(nd)):                       # parents come before their children
        if nd[k] < 0:
            cand = items[L[k]:R[k]]
            costs.append(int(depth[k] + rows[cand].sum()))
            sizes.append(len(cand))
            depths.append(int(depth[k]))
        else:
            depth[L[k]] = depth[R[k]] = depth[k] + 1
    costs = np.array(costs)
    return {"worst_dot_products": int(costs.max()) if len(costs) else 0,
            "median_dot_products": float(np.median(costs)) if len(costs) else 0.0,
            "leaves": len(costs), "largest_leaf": int(max(sizes)) if sizes else 0,
            "depth": int(max(depths)) if depths else 0, "nodes": int(len(nd))}


def build_tree(law) -> dict:
    """The point-location structure of an :class:`~flexbeam.outer.law.ExplicitLaw`: the
    search tree over its regions' hyperplanes (:func:`build_search_tree`)."""
    return build_search_tree(law.regions, np.asarray(law.lower, float),
                             np.asarray(law.upper, float))


def locate_python(law, theta: np.ndarray) -> tuple[float, int]:
    """Reference point location (the C runtime does the same walk)."""
    if not np.all(np.isfinite(theta)):
        return 0.0, -1
    if np.any(theta < law.lower - _TOL) or np.any(theta > law.upper + _TOL):
        return 0.0, -1
    if law.tree is None:
        law.tree = build_tree(law)
    t = law.tree
    if not law.regions:
        return 0.0, -1
    k = 0
    while t["node_dim"][k] >= 0:
        side = float(np.dot(t["node_normal"][k], theta))
        k = t["node_left"][k] if side <= t["node_split"][k] else t["node_right"][k]
    for i in t["leaf_items"][t["node_left"][k]:t["node_right"][k]]:
        r = law.regions[i]
        if np.all(r.A @ theta <= r.b + _TOL):
            return float(r.f @ theta + r.g), int(i)
    return 0.0, -1


