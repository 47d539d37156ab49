r"""Remeshing (split / merge of segments) and T1 topological changes.

Both return a new :class:`~simulator.network.Network` and conserve the molecules exactly:
a split gives each half ``N/2`` (the concentration is unchanged), a merge adds the two ``N``,
a T1 keeps the short film's ``N``. Merges stay inside one film: a vertex or pin is never
removed.
"""

from __future__ import annotations

import numpy as np

from .network import INTERIOR, VERTEX, Network

#: Split with a limited linear reconstruction of Gamma (second order) rather than giving both
#: halves the same concentration (first order in the segment length).
LINEAR_SPLIT = True


def _slope(P, Nl, j) -> float:
    """Minmod-limited slope dGamma/ds of segment j of a film (0 at a single segment)."""
    def seg(k):
        d = P[k + 1] - P[k]
        l = float(np.hypot(d[0], d[1]))
        return Nl[k] / l, l

    g, l = seg(j)
    slopes = []
    if j > 0:
        gm, lm = seg(j - 1)
        slopes.append((g - gm) / (0.5 * (l + lm)))
    if j < len(Nl) - 1:
        gp, lp = seg(j + 1)
        slopes.append((gp - g) / (0.5 * (l + lp)))
    if not slopes:
        return 0.0
    if len(slopes) == 1:  # end segment: one-sided slope, limited to keep both halves > 0
        return float(np.clip(slopes[0], -2.0 * g / l, 2.0 * g / l))
    a, b = slopes
    return 0.0 if a * b <= 0 else (a if abs(a) < abs(b) else b)


def needs_remesh(net: Network, l_min: float, l_max: float) -> bool:
    """True if some segment is longer than ``l_max`` or a film of several segments has one
    shorter than ``l_min``."""
    for f in range(len(net.films)):
        l = net.segment_lengths(f)
        if np.any(l > l_max) or (len(l) > 1 and np.any(l < l_min)):
            return True
    return False


def remesh(net: Network, l_min: float, l_max: float) -> tuple[Network, int, int]:
    """Split segments longer than ``l_max`` at their midpoint and merge segments shorter
    than ``l_min`` with their shorter neighbour in the same film.

    Parameters
    ----------
    net : Network
    l_min, l_max : float
        Bounds on the segment length (d1); need ``l_max > 2 l_min``.

    Returns
    -------
    (Network, n_split, n_merge)
    """
    if not l_max > 2 * l_min:
        raise ValueError(f"need l_max > 2 l_min, got l_min={l_min}, l_max={l_max}")
    nodes = np.nonzero(net.kind != INTERIOR)[0]
    new_index = {int(p): i for i, p in enumerate(nodes)}
    X = [net.X[p] for p in nodes]
    kind = [int(net.kind[p]) for p in nodes]
    films, Ns = [], []
    n_split = n_merge = 0
    for f, n in zip(net.films, net.N, strict=True):
        P = [net.X[p] for p in f]
        Nl = list(n)
        # split
        j = 0
        while j < len(Nl):
            d = P[j + 1] - P[j]
            lj = float(np.hypot(d[0], d[1]))
            if lj > l_max:
                left = 0.5 * Nl[j] - _slope(P, Nl, j) * lj * lj / 8.0 if LINEAR_SPLIT \
                    else 0.5 * Nl[j]
                P.insert(j + 1, P[j] + 0.5 * d)
                Nl[j:j + 1] = [left, Nl[j] - left]
                n_split += 1
            else:
                j += 1
        # merge (the shortest first)
        while len(Nl) > 1:
            L = np.hypot(*np.diff(np.array(P), axis=0).T)
            j = int(np.argmin(L))
            if L[j] >= l_min:
                break
            if j == 0:
                k = 1
            elif j == len(Nl) - 1:
                k = j - 1
            else:
                k = j - 1 if L[j - 1] <= L[j + 1] else j + 1
            a, b = min(j, k), max(j, k)
            # remove the point shared by segments a and b (index b in P)
            del P[b]
            Nl[a:b + 1] = [Nl[a] + Nl[b]]
            n_merge += 1
        idx = [new_index[int(f[0])]]
        for p in P[1:-1]:
            X.append(p)
            kind.append(INTERIOR)
            idx.append(len(X) - 1)
        idx.append(new_index[int(f[-1])])
        films.append(idx)
        Ns.append(np.array(Nl))
    out = Network(X=np.array(X), kind=np.array(kind), films=tuple(films), N=tuple(Ns),
                  names=net.names)
    return out, n_split, n_merge


def find_t1(net: Network, threshold: float) -> int | None:
    """Index of a film that joins two vertices with a single segment shorter than
    ``threshold``, or None."""
    for i, f in enumerate(net.films):
        if len(f) == 2 and net.kind[f[0]] == VERTEX and net.kind[f[1]] == VERTEX:
            d = net.X[f[1]] - net.X[f[0]]
            if float(np.hypot(d[0], d[1])) < threshold:
                return i
    return None


def apply_t1(net: Network, film: int, new_length: float | None = None) -> Network:
    """Swap neighbours across the short film ``film`` (joining vertices A and B).

    The film is rotated by 90 degrees about its midpoint (Surface Evolver style) keeping its
    molecules; each new vertex keeps the two films, one formerly at A and one formerly at B,
    that lie on its side of the old film's line. ``new_length`` (default: unchanged) sets the
    rotated film's length, so that it does not flip straight back.
    """
    f = net.films[film]
    A, B = int(f[0]), int(f[1])
    xa, xb = net.X[A], net.X[B]
    m = 0.5 * (xa + xb)
    d = xb - xa
    half = 0.5 * d
    if new_length is not None:
        half = half * (0.5 * new_length / np.hypot(half[0], half[1]))
    nrm = np.array([-d[1], d[0]]) / np.hypot(d[0], d[1])
    others = []  # (film index, which end, direction from the vertex)
    for i, g in enumerate(net.films):
        if i == film:
            continue
        for end, p in ((0, int(g[0])), (-1, int(g[-1]))):
            if p in (A, B):
                q = net.X[g[1]] if end == 0 else net.X[g[-2]]
                others.append((i, end, float(np.dot(q - m, nrm))))
    if len(others) != 4:
        raise ValueError(f"T1 on film {film}: its vertices must carry 4 other film ends, "
                         f"found {len(others)}")
    others.sort(key=lambda e: -e[2])
    X = net.X.copy()
    r = np.array([-half[1], half[0]])  # half-film rotated by 90 degrees
    # A goes to the +nrm side (r is parallel to nrm), B to the -nrm side
    X[A], X[B] = m + r, m - r
    films = [g.copy() for g in net.films]
    for rank, (i, end, _) in enumerate(others):
        films[i][end] = A if rank < 2 else B
    return Network(X=X, kind=net.kind, films=tuple(films), N=net.N, names=net.names)
