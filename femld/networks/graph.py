"""Graph helpers the network generators, statistics and drawing share (numpy/scipy only)."""

from __future__ import annotations

import numpy as np

__all__ = ["components"]


def components(n: int, rows, cols) -> np.ndarray:
    """Connected-component label (n,) of each of ``n`` vertices joined by the undirected edges
    ``rows[k] - cols[k]`` (labels as :func:`scipy.sparse.csgraph.connected_components` numbers
    them); ``labels.max() + 1`` components, or none with ``n = 0``.  The welded nodes of a
    network, its clusters and its pruned junction graphs are all such components."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return connected_components(g, directed=False)[1]
