r"""Film networks: points, films (polylines of segments) and the molecules on each segment.

A :class:`Network` is a plain container (positions, films as point-index arrays, molecules per
segment). It is replaced, never mutated, by remeshing and T1s (:mod:`simulator.remesh`).
:func:`compile_topology` turns it into flat index arrays for the vectorised right-hand side
(:mod:`simulator.rhs`).

Point kinds: *pins* (fixed), *vertices* (three films meet; free) and *interior points* (two
segments of one film; free). Every film runs from a node (pin or vertex) to a node through
interior points. All quantities are dimensionless: lengths in d1, molecules in Gamma_eq d1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PIN, INTERIOR, VERTEX = 0, 1, 2


@dataclass(frozen=True)
class Network:
    """Points, films and molecules.

    Attributes
    ----------
    X : (n_points, 2) float array
        Point positions (units of d1).
    kind : (n_points,) int array
        ``PIN`` (0), ``INTERIOR`` (1) or ``VERTEX`` (2).
    films : tuple of int arrays
        Each film as the indices of its points, from its first node to its last.
    N : tuple of float arrays
        Molecules on each segment of each film (``len(N[f]) == len(films[f]) - 1``),
        units of Gamma_eq d1. The concentration of a segment is ``N / length``.
    names : tuple of str
        A name per film (e.g. ``"l1"``, ``"right-top"``).
    """

    X: np.ndarray
    kind: np.ndarray
    films: tuple
    N: tuple
    names: tuple = ()

    def __post_init__(self):
        X = np.array(self.X, dtype=float)
        if X.ndim != 2 or X.shape[1] != 2:
            raise ValueError(f"X must have shape (n, 2), got {X.shape}")
        kind = np.array(self.kind, dtype=np.int64)
        if kind.shape != (len(X),):
            raise ValueError("kind must have one entry per point")
        films = tuple(np.array(f, dtype=np.int64) for f in self.films)
        N = tuple(np.array(n, dtype=float) for n in self.N)
        if len(N) != len(films):
            raise ValueError("N must have one array per film")
        for i, (f, n) in enumerate(zip(films, N, strict=True)):
            if len(f) < 2 or len(n) != len(f) - 1:
                raise ValueError(f"film {i}: need >= 2 points and one N per segment")
            if kind[f[0]] == INTERIOR or kind[f[-1]] == INTERIOR:
                raise ValueError(f"film {i} must start and end at a pin or a vertex")
            if np.any(kind[f[1:-1]] != INTERIOR):
                raise ValueError(f"film {i}: inner points must be interior points")
            if not np.all(np.isfinite(n)) or np.any(n <= 0):
                raise ValueError(f"film {i}: molecules per segment must be finite and > 0")
        names = tuple(self.names) if self.names else tuple(f"film{i}" for i in range(len(films)))
        object.__setattr__(self, "X", X)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "films", films)
        object.__setattr__(self, "N", N)
        object.__setattr__(self, "names", names)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_nodes(cls, nodes, fixed, film_ends, h: float, *, Gamma0: float = 1.0,
                   names=()) -> Network:
        """Straight films between nodes, each cut into segments of length about ``h``.

        Parameters
        ----------
        nodes : (n_nodes, 2) array
            Pin and vertex positions (d1).
        fixed : (n_nodes,) bool array
            True for pins, False for three-fold vertices.
        film_ends : sequence of (i, j)
            Node indices at the two ends of each film.
        h : float
            Target segment length (d1).
        Gamma0 : float
            Initial uniform concentration (Gamma_eq).
        """
        nodes = np.asarray(nodes, dtype=float)
        fixed = np.asarray(fixed, dtype=bool)
        X = [p for p in nodes]
        kind = [PIN if f else VERTEX for f in fixed]
        films, N = [], []
        for a, b in film_ends:
            L = float(np.linalg.norm(nodes[b] - nodes[a]))
            n = max(1, int(round(L / h)))
            idx = [a]
            for k in range(1, n):
                X.append(nodes[a] + (nodes[b] - nodes[a]) * k / n)
                kind.append(INTERIOR)
                idx.append(len(X) - 1)
            idx.append(b)
            films.append(idx)
            N.append(np.full(n, Gamma0 * L / n))
        return cls(X=np.array(X), kind=np.array(kind), films=tuple(films), N=tuple(N),
                   names=tuple(names))

    @classmethod
    def device(cls, geometry, h: float) -> Network:
        """The five films right after the T1 (straight, Gamma = 1), films in
        :class:`~simulator.result.Snapshot` order: new film (left to right vertex), then the
        lateral films left-bottom, left-top, right-bottom, right-top (vertex to pin)."""
        pins = np.asarray(geometry.pins, dtype=float)
        verts = geometry.initial_vertices()
        nodes = np.vstack([pins, verts])  # 0..3 pins, 4 left vertex, 5 right vertex
        fixed = [True] * 4 + [False, False]
        ends = [(4, 5), (4, 0), (4, 1), (5, 2), (5, 3)]
        return cls.from_nodes(nodes, fixed, ends, h,
                              names=("l1", "left-bottom", "left-top", "right-bottom",
                                     "right-top"))

    @classmethod
    def pre_t1(cls, pins, vertices, h: float) -> Network:
        """The configuration before a T1: a central film joining a bottom vertex (films to the
        two bottom pins) and a top vertex (films to the two top pins).

        Parameters
        ----------
        pins : (4, 2) array
            ``[left-bottom, left-top, right-bottom, right-top]`` (d1).
        vertices : (2, 2) array
            Bottom and top vertex positions (d1).
        """
        nodes = np.vstack([np.asarray(pins, float), np.asarray(vertices, float)])
        ends = [(4, 5), (4, 0), (5, 1), (4, 2), (5, 3)]
        return cls.from_nodes(nodes, [True] * 4 + [False] * 2, ends, h,
                              names=("central", "bottom-left", "top-left", "bottom-right",
                                     "top-right"))

    @classmethod
    def single_film(cls, points, *, Gamma=None, N=None) -> Network:
        """One film pinned at both ends, through the given points.

        Parameters
        ----------
        points : (n, 2) array
            Positions (d1); the first and last are pins.
        Gamma : (n - 1,) array, optional
            Concentration per segment (default 1); molecules are ``Gamma * length``.
        N : (n - 1,) array, optional
            Molecules per segment (overrides ``Gamma``).
        """
        P = np.asarray(points, dtype=float)
        lengths = np.linalg.norm(np.diff(P, axis=0), axis=1)
        if N is None:
            G = np.ones(len(P) - 1) if Gamma is None else np.asarray(Gamma, float)
            N = G * lengths
        kind = np.full(len(P), INTERIOR)
        kind[0] = kind[-1] = PIN
        return cls(X=P, kind=kind, films=(np.arange(len(P)),), N=(np.asarray(N, float),),
                   names=("film",))

    # ------------------------------------------------------------------ queries
    def film_xy(self, f: int) -> np.ndarray:
        """(n, 2) positions of film ``f``."""
        return self.X[self.films[f]]

    def segment_lengths(self, f: int) -> np.ndarray:
        return np.linalg.norm(np.diff(self.film_xy(f), axis=0), axis=1)

    def Gamma(self, f: int) -> np.ndarray:
        """Concentration of each segment of film ``f`` (Gamma_eq)."""
        return self.N[f] / self.segment_lengths(f)

    def total_molecules(self) -> float:
        return float(sum(float(np.sum(n)) for n in self.N))

    def with_state(self, X: np.ndarray, N_flat: np.ndarray) -> Network:
        """Same topology with new positions and molecules (``N_flat`` in film order)."""
        out, k = [], 0
        for n in self.N:
            out.append(np.array(N_flat[k:k + len(n)], dtype=float))
            k += len(n)
        X = np.array(X, dtype=float)
        if X.shape != self.X.shape or not np.all(np.isfinite(X)) or not all(
                np.all(n > 0) for n in out):
            return Network(X=X, kind=self.kind, films=self.films, N=tuple(out),
                           names=self.names)  # full validation (raises)
        new = object.__new__(Network)  # same, already validated topology: skip the checks
        for name, value in (("X", X), ("kind", self.kind), ("films", self.films),
                            ("N", tuple(out)), ("names", self.names)):
            object.__setattr__(new, name, value)
        return new


@dataclass(frozen=True)
class Topology:
    """Flat index arrays of a :class:`Network` for the vectorised right-hand side.

    Segments are numbered film by film. ``seg_a``/``seg_b`` are the first/second point of each
    segment (film direction). Interior points ``ip`` have the segment ending at them
    (``ip_prev``) and the one starting at them (``ip_next``), and the two nodes ``ip_A``,
    ``ip_B`` at the ends of their film. Vertices ``vp`` have three segments ``v_seg`` (labelled
    1 = the film joining another vertex or the first film, 2 = the other film whose far end has
    the larger y, 3 = the third), with ``v_sign`` = +1 if the segment starts at the vertex.
    """

    n_points: int
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_film: np.ndarray
    film_start: np.ndarray
    ip: np.ndarray
    ip_prev: np.ndarray
    ip_next: np.ndarray
    ip_A: np.ndarray
    ip_B: np.ndarray
    vp: np.ndarray
    v_seg: np.ndarray
    v_sign: np.ndarray
    v_film: np.ndarray
    v_seg2: np.ndarray


def compile_topology(net: Network) -> Topology:
    """Flatten ``net`` into a :class:`Topology` (see there)."""
    seg_a, seg_b, seg_film, film_start = [], [], [], []
    ip, ip_prev, ip_next, ip_A, ip_B = [], [], [], [], []
    touching: dict[int, list] = {}
    k = 0
    for fi, f in enumerate(net.films):
        film_start.append(k)
        n = len(f) - 1
        seg_a.extend(f[:-1])
        seg_b.extend(f[1:])
        seg_film.extend([fi] * n)
        for m in range(1, n):
            ip.append(f[m])
            ip_prev.append(k + m - 1)
            ip_next.append(k + m)
            ip_A.append(f[0])
            ip_B.append(f[-1])
        touching.setdefault(int(f[0]), []).append((k, 1, fi, int(f[-1]), k + min(1, n - 1)))
        touching.setdefault(int(f[-1]), []).append((k + n - 1, -1, fi, int(f[0]),
                                                    k + max(n - 2, 0)))
        k += n
    film_start.append(k)
    vp = np.nonzero(net.kind == VERTEX)[0]
    v_seg = np.zeros((len(vp), 3), dtype=np.int64)
    v_sign = np.zeros((len(vp), 3))
    v_film = np.zeros((len(vp), 3), dtype=np.int64)
    v_seg2 = np.zeros((len(vp), 3), dtype=np.int64)
    for r, v in enumerate(vp):
        inc = touching.get(int(v), [])
        if len(inc) != 3:
            raise ValueError(f"vertex {v} has {len(inc)} films; a vertex needs exactly 3")
        # label 1: a film joining another vertex (else the lowest film index); then the other
        # two ordered by the y of their far end, larger first (label 2 = +y side).
        joins = [e for e in inc if net.kind[e[3]] == VERTEX]
        first = min(joins or inc, key=lambda e: e[2])
        rest = sorted((e for e in inc if e is not first), key=lambda e: -net.X[e[3], 1])
        for c, e in enumerate([first, *rest]):
            v_seg[r, c], v_sign[r, c], v_film[r, c], v_seg2[r, c] = e[0], e[1], e[2], e[4]
    arr = lambda a: np.asarray(a, dtype=np.int64)  # noqa: E731
    return Topology(n_points=len(net.X), seg_a=arr(seg_a), seg_b=arr(seg_b),
                    seg_film=arr(seg_film), film_start=arr(film_start), ip=arr(ip),
                    ip_prev=arr(ip_prev), ip_next=arr(ip_next), ip_A=arr(ip_A), ip_B=arr(ip_B),
                    vp=vp.astype(np.int64), v_seg=v_seg, v_sign=v_sign, v_film=v_film,
                    v_seg2=v_seg2)
