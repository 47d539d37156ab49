r"""Velocities of points and vertices and the vertex transfer: the right-hand side.

For a fixed topology, :class:`Dynamics` maps the state vector ``y`` to ``dy/dt``. Everything is
dimensionless (lengths d1, tensions gamma_eq, concentrations Gamma_eq, time T_lambda).

Discretisation (each film a polyline of segments j with molecules N_j, length l_j,
:math:`\Gamma_j = N_j/l_j`, :math:`\gamma_j = 1 - \hat E\ln\Gamma_j`, Eq. Langmuir_Dless;
``vf``: :math:`\gamma\equiv 1`). The force on a point is the sum over its segments of
:math:`\gamma_j` times the unit vector along the segment away from the point.

* Interior point, tangent t = bisector of the two segment directions, normal n, and
  :math:`h = (l_- + l_+)/2`: :math:`v = (F\cdot n/h)\,n + (F\cdot t/(\hat\mu h))\,t`: the discrete
  :math:`v_n = -\gamma K` (Eq. VF_Dless) and :math:`\hat\mu v_t = \partial\gamma/\partial s`
  (Eq. Marangoni_Dless). ``vf`` keeps the normal part only.
* Vertex, net force :math:`F = \sum_i \gamma_i e_i` over its three segments:
  ``vertex_drag="sum"``: :math:`v = F/\sum l_i` (paper Eq. vertex_Dless);
  ``"half"``: :math:`v = F/(\sum l_i/2)`; ``"normal"`` (default): :math:`M v = F`,
  :math:`M = \sum_i (l_i/2)\, n_i n_i^T`: the plate drag on the normal motion of the three
  adjacent half-segments, the same discretisation as at an interior point. (A surface drag
  :math:`\hat\mu (l_i/2) e_i e_i^T` on their tangential motion as well was tried and
  rejected: it is an O(1) change of the vertex mobility that vanishes only linearly with the
  segment length; measured t80 at h = 0.04/0.02/0.01: 1.388/1.366/1.356 with it,
  1.3465/1.3462/1.3457 without, for Ê = μ̂ = 1.)
* ``st``: each film stays straight between its end nodes; interior points are stored as their
  fraction ``f`` along the chord and slide along it with the Marangoni velocity (lab frame).
  Vertex drag (``"normal"``): the plate drag of whole straight films rotating about their far
  end, :math:`\int_0^L v_n^2 ds` with :math:`v_n` linear in s, giving :math:`(L/3) n n^T` on a
  vertex (and :math:`(L/6) n n^T` coupling the two vertices of a film joining two vertices),
  and no tangential drag (as for the other models).
* Transfer at each vertex (Eq. Satomi_Dless), on its three segments:
  ``"symmetric"``: :math:`dN_i/dt = (\hat D_m/2)\sum_{k\ne i}(\gamma_i-\gamma_k)`;
  ``"cyclic"``: :math:`dN_i/dt = \hat D_m(\gamma_i - \gamma_{i+1})` (labels of
  :class:`~simulator.network.Topology`). Both sum to zero at each vertex.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import SimulationError
from .network import Network, Topology, compile_topology

FILM_MODELS = ("vf", "vfst", "st")
#: Transfer driven by the tensions *at the vertex*, extrapolated linearly from the two segments
#: nearest to it (instead of the vertex segments' own tensions, which sit l/2 away): measured on a
#: Y-junction, the transferred molecules then converge ~20x better at h = 0.08-0.04.
EXTRAPOLATE = True
#: Up to this many vertices the vertex velocities of the fast path are computed with Python
#: scalars (measured 5.7 instead of 12.2 us for the device's two vertices); above, vectorised.
SCALAR_VERTICES = 8


class Dynamics:
    """Right-hand side for one topology.

    Parameters
    ----------
    net : Network
        Topology and current state.
    params : Params
        Physical parameters and switches.
    model : {"vf", "vfst", "st"}
    """

    def __init__(self, net: Network, params, model: str):
        if model not in FILM_MODELS:
            raise ValueError(f"film model must be one of {FILM_MODELS}, got {model!r}")
        self.net = net
        self.model = model
        self.topo: Topology = compile_topology(net)
        tp = self.topo
        self.E = 0.0 if model == "vf" else float(params.E_hat)
        self.mu = float(params.mu_hat)
        self.Dm = 0.0 if model == "vf" else float(params.Dm)
        self.cyclic = params.transfer == "cyclic"
        self.drag = params.vertex_drag
        self.nv, self.nip, self.nseg = len(tp.vp), len(tp.ip), len(tp.seg_a)
        self.coord = 2 * self.nv + (self.nip if model == "st" else 2 * self.nip)
        self.n = self.coord + self.nseg
        # points of each film's ends, for st
        if model == "st":
            nf = len(net.films)
            fa = np.array([f[0] for f in net.films])
            fb = np.array([f[-1] for f in net.films])
            row = np.full(tp.n_points, -1)
            row[tp.vp] = np.arange(self.nv)
            self._fa, self._fb = fa, fb
            self._ra, self._rb = row[fa], row[fb]
            self._nf = nf
            self._ip_film = tp.seg_film[tp.ip_next]
            self._st_setup()
        self._setup_fast()
        nseg_film = np.diff(tp.film_start)
        self._multi = nseg_film[tp.seg_film] > 1
        kind = net.kind
        self._t1_segs = np.array([tp.film_start[i] for i, f in enumerate(net.films)
                                  if len(f) == 2 and kind[f[0]] == 2 and kind[f[1]] == 2],
                                 dtype=np.int64)
        # scale of each state component for the error norm
        h = np.concatenate([n for n in net.N]) if self.nseg else np.zeros(0)
        self.scale = np.concatenate([np.ones(self.coord), np.full(self.nseg, max(np.mean(h), 1e-12))
                                     if self.nseg else np.zeros(0)])

    # ------------------------------------------------------------------ state <-> network
    def pack(self, net: Network | None = None) -> np.ndarray:
        net = self.net if net is None else net
        tp = self.topo
        X = net.X
        N = np.concatenate(net.N)
        if self.model == "st":
            A, B = X[tp.ip_A], X[tp.ip_B]
            d = B - A
            f = np.einsum("ij,ij->i", X[tp.ip] - A, d) / np.einsum("ij,ij->i", d, d)
            return np.concatenate([X[tp.vp].ravel(), f, N])
        return np.concatenate([X[tp.vp].ravel(), X[tp.ip].ravel(), N])

    def unpack(self, y: np.ndarray):
        """Full positions (n_points, 2) and flat molecules from ``y``."""
        tp = self.topo
        X = self.net.X.copy()
        nv2 = 2 * self.nv
        X[tp.vp] = y[:nv2].reshape(-1, 2)
        if self.model == "st":
            f = y[nv2:self.coord]
            X[tp.ip] = (1 - f)[:, None] * X[tp.ip_A] + f[:, None] * X[tp.ip_B]
        else:
            X[tp.ip] = y[nv2:self.coord].reshape(-1, 2)
        return X, y[self.coord:]

    def network(self, y: np.ndarray) -> Network:
        X, N = self.unpack(y)
        return self.net.with_state(X, N)

    # ------------------------------------------------------------------ physics
    def segments(self, X: np.ndarray, N: np.ndarray):
        """Segment lengths, unit vectors and tensions."""
        tp = self.topo
        d = X[tp.seg_b] - X[tp.seg_a]
        l = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        u = d / l[:, None]
        if self.E == 0.0:
            g = np.ones_like(l)
        else:
            g = 1.0 - self.E * np.log(N / l)
        return l, u, g

    def transfer(self, g: np.ndarray, l: np.ndarray) -> np.ndarray:
        tp = self.topo
        if self.Dm == 0.0 or self.nv == 0:
            return np.zeros(self.nseg)
        gv = g[tp.v_seg]
        if EXTRAPOLATE:
            l0, l1 = l[tp.v_seg], l[tp.v_seg2]
            gv = gv - (g[tp.v_seg2] - gv) * l0 / (l0 + l1)
        if self.cyclic:
            q = self.Dm * (gv - np.roll(gv, -1, axis=1))
        else:
            q = 0.5 * self.Dm * (3.0 * gv - gv.sum(axis=1, keepdims=True))
        return np.bincount(tp.v_seg.ravel(), q.ravel(), minlength=self.nseg)

    def rhs_reference(self, y: np.ndarray) -> np.ndarray:
        """dy/dt by the plain (n, 2)-array path (for testing the fast path)."""
        V, W, dN, fdot = self.velocities(y)
        if self.model == "st":
            return np.concatenate([V.ravel(), fdot, dN])
        return np.concatenate([V.ravel(), W.ravel(), dN])

    def velocities(self, y: np.ndarray):
        """Vertex velocities (nv, 2), interior-point velocities (nip, 2), dN/dt, and for st
        the fraction rates."""
        tp = self.topo
        X, N = self.unpack(y)
        l, u, g = self.segments(X, N)
        mu = self.mu
        # ---- vertices: net force
        e = u[tp.v_seg] * tp.v_sign[:, :, None]
        gv = g[tp.v_seg]
        lv = l[tp.v_seg]
        F = np.einsum("vk,vkd->vd", gv, e)
        if self.model == "st":
            self._f_current = y[2 * self.nv:self.coord]
            return self._st(X, l, u, g, e, lv, F, N)
        if self.drag == "sum":
            V = F / lv.sum(axis=1)[:, None]
        elif self.drag == "half":
            V = 2.0 * F / lv.sum(axis=1)[:, None]
        else:
            V = _solve_vertex(lv, e, 0.0, F)
        # ---- interior points
        up, un = u[tp.ip_prev], u[tp.ip_next]
        gp, gn = g[tp.ip_prev], g[tp.ip_next]
        h = 0.5 * (l[tp.ip_prev] + l[tp.ip_next])
        t = up + un
        t /= np.sqrt(t[:, 0] ** 2 + t[:, 1] ** 2)[:, None]
        nrm = np.column_stack([-t[:, 1], t[:, 0]])
        Fi = gn[:, None] * un - gp[:, None] * up
        Fn = np.einsum("ij,ij->i", Fi, nrm) / h
        W = Fn[:, None] * nrm
        if self.model == "vfst":
            Ft = np.einsum("ij,ij->i", Fi, t) / (mu * h)
            W = W + Ft[:, None] * t
        dN = self.transfer(g, l)
        return V, W, dN, None

    def _st_setup(self):
        """Flat indices of the straight-film drag matrix (bincount assembly)."""
        nv = self.nv
        films, idx, coef, pq = [], [], [], []
        for i in range(self._nf):
            a, b = int(self._ra[i]), int(self._rb[i])
            blocks = []
            if a >= 0:
                blocks.append((a, a, 1 / 3))
            if b >= 0:
                blocks.append((b, b, 1 / 3))
            if a >= 0 and b >= 0:
                blocks += [(a, b, 1 / 6), (b, a, 1 / 6)]
            for r1, r2, c in blocks:
                for p in (0, 1):
                    for q in (0, 1):
                        films.append(i)
                        idx.append((2 * r1 + p) * 2 * nv + 2 * r2 + q)
                        coef.append(c)
                        pq.append(2 * p + q)
        self._K_film = np.array(films, dtype=np.int64)
        self._K_idx = np.array(idx, dtype=np.int64)
        self._K_coef = np.array(coef)
        self._K_pq = np.array(pq, dtype=np.int64)

    def _st_matrix(self, X, e=None, lv=None):
        """(2 nv, 2 nv) drag matrix of the vertices in the st model (see module docs)."""
        nv = self.nv
        c = X[self._fb] - X[self._fa]
        Lf = np.sqrt(c[:, 0] ** 2 + c[:, 1] ** 2)
        tx, ty = c[:, 0] / Lf, c[:, 1] / Lf
        nn = np.stack([1 - tx * tx, -tx * ty, -tx * ty, 1 - ty * ty])  # (4, n_films)
        fi = self._K_film
        w = self._K_coef * Lf[fi] * nn[self._K_pq, fi]
        return np.bincount(self._K_idx, w, minlength=4 * nv * nv).reshape(2 * nv, 2 * nv)

    def _st(self, X, l, u, g, e, lv, F, N):
        tp = self.topo
        mu, nv = self.mu, self.nv
        if self.drag == "normal" and nv:
            K = self._st_matrix(X, e, lv)
            V = np.linalg.solve(K, F.ravel()).reshape(nv, 2)
        elif nv:
            s = lv.sum(axis=1)[:, None]
            V = F / s if self.drag == "sum" else 2.0 * F / s
        else:
            V = np.zeros((0, 2))
        # interior: slide along the chord with the Marangoni velocity (lab frame)
        Vfull = np.zeros((tp.n_points, 2))
        Vfull[tp.vp] = V
        A, B = X[tp.ip_A], X[tp.ip_B]
        c = B - A
        L = np.sqrt(c[:, 0] ** 2 + c[:, 1] ** 2)
        t = c / L[:, None]
        h = 0.5 * (l[tp.ip_prev] + l[tp.ip_next])
        vt = (g[tp.ip_next] - g[tp.ip_prev]) / (mu * h)
        f = self._f_current
        rigid = (1 - f)[:, None] * Vfull[tp.ip_A] + f[:, None] * Vfull[tp.ip_B]
        fdot = (vt - np.einsum("ij,ij->i", rigid, t)) / L
        W = rigid + (fdot * L)[:, None] * t
        return V, W, self.transfer(g, l), fdot

    def needs_topology_change(self, X: np.ndarray, l_min: float, l_max: float,
                              t1_length: float) -> bool:
        """True if a segment is outside [l_min, l_max] (l_min only in films of several
        segments) or a single-segment film joining two vertices is shorter than t1_length."""
        tp = self.topo
        d = X[tp.seg_b] - X[tp.seg_a]
        l = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        if np.any(l > l_max) or np.any(l[self._multi] < l_min):
            return True
        return bool(np.any(l[self._t1_segs] < t1_length))

    def _setup_fast(self):
        """Index arrays of the vectorised right-hand sides (positions as complex numbers)."""
        tp = self.topo
        pins = np.nonzero(self.net.kind == 0)[0]
        local = np.full(tp.n_points, -1)
        local[tp.vp] = np.arange(self.nv)
        local[tp.ip] = self.nv + np.arange(self.nip)
        local[pins] = self.nv + self.nip + np.arange(len(pins))
        self._pinz = self.net.X[pins, 0] + 1j * self.net.X[pins, 1]
        self._sa, self._sb = local[tp.seg_a], local[tp.seg_b]
        self._zbuf = np.concatenate([np.zeros(self.nv + self.nip, np.complex128), self._pinz])
        # one gather for both neighbours of the interior points: [prev..., next...]
        self._ipn = np.concatenate([tp.ip_prev, tp.ip_next])
        # one gather for the vertex segments and the next ones along their films
        self._vv = np.stack([tp.v_seg, tp.v_seg2])  # (2, nv, 3)
        self._vflat = tp.v_seg.ravel()
        self._vsign = tp.v_sign.astype(np.complex128)
        # transfer as a (3, 3) matrix acting on the three vertex tensions of each vertex
        if self.cyclic:  # dN_i = Dm (g_i - g_{i+1})
            Q = self.Dm * (np.eye(3) - np.roll(np.eye(3), 1, axis=0))
        else:  # dN_i = (Dm/2) (3 g_i - sum_k g_k)
            Q = 0.5 * self.Dm * (3.0 * np.eye(3) - np.ones((3, 3)))
        self._Q = Q
        self._inv_mu = 1.0 / self.mu
        if self.model == "st":
            # node array = [vertices, pins]; interior points between their film's end nodes
            node = np.full(tp.n_points, -1)
            node[tp.vp] = np.arange(self.nv)
            node[pins] = self.nv + np.arange(len(pins))
            self._ipA, self._ipB = node[tp.ip_A], node[tp.ip_B]
            self._fA, self._fB = node[self._fa], node[self._fb]
            self._zeros_pins = np.zeros(len(pins), dtype=np.complex128)

    def _rhs_fast(self, y: np.ndarray) -> np.ndarray:
        # Positions as complex numbers x + iy (a zero-copy view of the interleaved state).
        # Written for few numpy calls (the arrays are small, each call costs ~1 us of
        # overhead); the plain (n, 2) path is :meth:`rhs_reference`.
        c, nv, nip = self.coord, self.nv, self.nip
        z = self._zbuf  # [free points, pins]; the pins are constant
        z[:c // 2] = y[:c].view(np.complex128)
        d = z[self._sb] - z[self._sa]
        l = np.abs(d)
        u = d / l
        N = y[c:]
        out = np.empty(self.n)
        oz = out[:c].view(np.complex128)
        transfer = self.E != 0.0 and self.Dm != 0.0 and nv
        if self.E == 0.0:
            g, gu = None, u
        else:
            g = np.log(N / l)
            g *= -self.E
            g += 1.0  # g = 1 - E ln(N/l)
            gu = g * u
        if nv:
            vs = self.topo.v_seg
            if transfer:
                L = l[self._vv]
                lv = L[0]
            else:
                lv = l[vs]
            add = np.add.reduce
            F = add(gu[vs] * self._vsign, axis=1)
            if self.drag == "normal" and nv <= SCALAR_VERTICES:
                # the same formula as below with Python scalars (few vertices: cheaper than
                # a dozen numpy calls on (nv,)-arrays)
                res = []
                rows = zip(F.tolist(), lv.tolist(), (d[vs] * u[vs]).tolist(), strict=True)
                for f, ll, du in rows:
                    W = ll[0] + ll[1] + ll[2]
                    S = du[0] + du[1] + du[2]
                    den = W * W - (S.real * S.real + S.imag * S.imag)
                    # a degenerate trial state gives NaN (rejected by the caller), as numpy
                    res.append(4.0 * (W * f + S * f.conjugate()) / den if den != 0.0
                               else complex(math.nan, math.nan))
                oz[:nv] = res
            elif self.drag == "normal":
                # sum_i (l_i/2)(I - e_i e_i^T) v = F  <=>  (W v - S conj(v))/2 = F with
                # W = sum l_i, S = sum l_i e_i^2 = sum d_i u_i (e_i = +-u_i):
                # v = 4 (W F + S conj F) / (W^2 - |S|^2)
                W = add(lv, axis=1)
                S = add(d[vs] * u[vs], axis=1)
                Sa = np.abs(S)
                oz[:nv] = 4.0 * (W * F + S * F.conj()) / (W * W - Sa * Sa)
            else:
                oz[:nv] = F * ((1.0 if self.drag == "sum" else 2.0) / add(lv, axis=1))
        if nip:
            U = u[self._ipn]
            up, un = U[:nip], U[nip:]
            t = up + un
            t /= np.abs(t)
            G = gu[self._ipn]
            q = (G[nip:] - G[:nip]) * t.conj()  # (F.t) + i (F.n), n = i t
            Lh = l[self._ipn]
            hinv = 2.0 / (Lh[:nip] + Lh[nip:])
            if self.model == "vfst":
                q.real *= self._inv_mu
            else:
                q.real = 0.0
            q *= hinv
            np.multiply(t, q, out=oz[nv:])
        if transfer:
            G = g[self._vv]
            gv = G[0] - (G[1] - G[0]) * (L[0] / (L[0] + L[1])) if EXTRAPOLATE else G[0]
            out[c:] = np.bincount(self._vflat, (gv @ self._Q).ravel(), minlength=self.nseg)
        else:
            out[c:] = 0.0
        return out

    def _rhs_fast_st(self, y: np.ndarray) -> np.ndarray:
        tp = self.topo
        nv, c = self.nv, self.coord
        nv2 = 2 * nv
        zn = np.concatenate([y[:nv2].view(np.complex128), self._pinz])  # nodes
        f = y[nv2:c]
        zA, zB = zn[self._ipA], zn[self._ipB]
        chord = zB - zA
        z = np.concatenate([zn[:nv], zA + f * chord, self._pinz])
        d = z[self._sb] - z[self._sa]
        l = np.abs(d)
        u = d / l
        N = y[c:]
        g = 1.0 - self.E * np.log(N / l) if self.E != 0.0 else np.ones_like(l)
        out = np.empty(self.n)
        if nv:
            vs = tp.v_seg
            e = u[vs] * tp.v_sign
            lv = l[vs]
            F = (g[vs] * e).sum(axis=1)
            if self.drag == "normal":
                cf = zn[self._fB] - zn[self._fA]
                Lf = np.abs(cf)
                tf = cf / Lf
                tx, ty = tf.real, tf.imag
                nn = np.stack([1 - tx * tx, -tx * ty, -tx * ty, 1 - ty * ty])
                fi = self._K_film
                K = np.bincount(self._K_idx, self._K_coef * Lf[fi] * nn[self._K_pq, fi],
                                minlength=4 * nv * nv).reshape(nv2, nv2)
                rhsF = np.empty(nv2)
                rhsF[0::2], rhsF[1::2] = F.real, F.imag
                out[:nv2] = np.linalg.solve(K, rhsF)
            else:
                V = F * ((1.0 if self.drag == "sum" else 2.0) / lv.sum(axis=1))
                out[0:nv2:2], out[1:nv2:2] = V.real, V.imag
            Vn = np.concatenate([out[:nv2].view(np.complex128), self._zeros_pins])
        else:
            Vn = self._zeros_pins
        if self.nip:
            L = np.abs(chord)
            t = chord / L
            h = 0.5 * (l[tp.ip_prev] + l[tp.ip_next])
            vt = (g[tp.ip_next] - g[tp.ip_prev]) / (self.mu * h)
            rigid = (1 - f) * Vn[self._ipA] + f * Vn[self._ipB]
            out[nv2:c] = (vt - (rigid * t.conj()).real) / L
        out[c:] = self.transfer(g, l) if (self.Dm != 0.0 and self.E != 0.0) else 0.0
        return out

    def rhs(self, y: np.ndarray) -> np.ndarray:
        """dy/dt."""
        if self.model != "st":
            return self._rhs_fast(y)
        if self.drag in ("normal", "sum", "half"):
            return self._rhs_fast_st(y)
        V, W, dN, fdot = self.velocities(y)
        if self.model == "st":
            return np.concatenate([V.ravel(), fdot, dN])
        return np.concatenate([V.ravel(), W.ravel(), dN])

    def max_rates(self, y: np.ndarray, ydot: np.ndarray | None = None):
        """(max point speed, max |dN/dt|) at state ``y`` (``ydot = rhs(y)`` if given).

        For ``st`` the interior speeds are bounded by max vertex speed + |df/dt| L (an upper
        bound, so equilibrium is never declared early)."""
        ydot = self.rhs(y) if ydot is None else ydot
        nv2 = 2 * self.nv
        sp = 0.0
        if self.nv:
            V = ydot[:nv2]
            sp = float(np.sqrt(np.max(V[0::2] ** 2 + V[1::2] ** 2)))
        if self.nip:
            if self.model == "st":
                X, _ = self.unpack(y)
                tp = self.topo
                L = np.hypot(*(X[tp.ip_B] - X[tp.ip_A]).T)
                sp = sp + float(np.max(np.abs(ydot[nv2:self.coord]) * L))
            else:
                W = ydot[nv2:self.coord]
                sp = max(sp, float(np.sqrt(np.max(W[0::2] ** 2 + W[1::2] ** 2))))
        dN = ydot[self.coord:]
        return sp, float(np.max(np.abs(dN))) if len(dN) else 0.0

    def jacobian_sparsity(self):
        """A superset of the non-zero pattern of d(rhs)/dy, as a scipy sparse (n, n) matrix.

        Derived from the topology (which segments each output and each segment depend on), for
        the finite-difference Jacobian of the implicit tail integrator."""
        from scipy.sparse import coo_matrix

        tp = self.topo
        nv, nip, c = self.nv, self.nip, self.coord
        st = self.model == "st"
        row_of = {int(p): r for r, p in enumerate(tp.vp)}
        ip_row = {int(p): r for r, p in enumerate(tp.ip)}

        def point_cols(p: int, film: int) -> list:
            if p in row_of:
                r = row_of[p]
                return [2 * r, 2 * r + 1]
            if p in ip_row:
                r = ip_row[p]
                if st:  # position = fraction + the film's end vertices
                    f = self.net.films[film]
                    cols = [2 * nv + r]
                    for q in (int(f[0]), int(f[-1])):
                        if q in row_of:
                            cols += [2 * row_of[q], 2 * row_of[q] + 1]
                    return cols
                return [2 * nv + 2 * r, 2 * nv + 2 * r + 1]
            return []  # a pin

        seg_cols = []
        for k in range(self.nseg):
            fi = int(tp.seg_film[k])
            seg_cols.append(set(point_cols(int(tp.seg_a[k]), fi))
                            | set(point_cols(int(tp.seg_b[k]), fi)) | {c + k})
        rows: dict[int, set] = {}
        vdeps = set()
        for r in range(nv):
            dep = set().union(*(seg_cols[int(k)] for k in tp.v_seg[r]))
            if st:
                dep |= set(range(2 * nv))
            for comp in (2 * r, 2 * r + 1):
                rows[comp] = dep
            vdeps |= dep
        if st and nv:  # the straight-film drag matrix couples all vertices
            for comp in range(2 * nv):
                rows[comp] = vdeps | set(range(2 * nv))
            vdeps = rows[0] if nv else set()
        for r in range(nip):
            dep = seg_cols[int(tp.ip_prev[r])] | seg_cols[int(tp.ip_next[r])]
            if st:
                rows[2 * nv + r] = dep | vdeps
            else:
                rows[2 * nv + 2 * r] = rows[2 * nv + 2 * r + 1] = dep
        for r in range(nv):
            segs = list(tp.v_seg[r]) + list(tp.v_seg2[r])
            dep = set().union(*(seg_cols[int(k)] for k in segs))
            for k in tp.v_seg[r]:
                rows[c + int(k)] = rows.get(c + int(k), set()) | dep
        ri, ci = [], []
        for i, dep in rows.items():
            ri.extend([i] * len(dep))
            ci.extend(dep)
        ri.extend(range(self.n))  # the diagonal, always
        ci.extend(range(self.n))
        m = coo_matrix((np.ones(len(ri)), (ri, ci)), shape=(self.n, self.n)).tocsr()
        m.data[:] = 1.0
        return m

    def spectral_radius_bound(self, y: np.ndarray) -> float:
        """An upper estimate (Gershgorin-type) of the spectral radius of d(rhs)/dy."""
        tp = self.topo
        X, N = self.unpack(y)
        l, u, g = self.segments(X, N)
        E, mu = self.E, self.mu
        rho = 0.0
        self._rho_parts = {}
        if self.nip:
            lp, ln = l[tp.ip_prev], l[tp.ip_next]
            h = 0.5 * (lp + ln)
            gmax = np.maximum(np.abs(g[tp.ip_prev]), np.abs(g[tp.ip_next]))
            # normal (curvature) and tangential (Marangoni) blocks decouple on straight films
            c = (0.0 if self.model == "st" else 1.0) * gmax
            if self.model != "vf":
                c = np.maximum(c, E / mu)
            rho = max(rho, float(np.max(2.0 * c * (1 / lp + 1 / ln) / h)))
            self._rho_parts["interior"] = rho
        if self.nv:
            lv = l[tp.v_seg]
            gv = np.abs(g[tp.v_seg])
            e = u[tp.v_seg] * tp.v_sign[:, :, None]
            if self.drag == "normal" and self.model != "st":
                # 2 x largest eigenvalue of M^-1 A, A = d(force)/d(vertex position)
                ex, ey = e[:, :, 0], e[:, :, 1]
                ga = gv / lv
                ea = E / lv
                Aa = np.sum(ga * (1 - ex * ex) + ea * ex * ex, axis=1)
                Ab = np.sum((ea - ga) * ex * ey, axis=1)
                Ad = np.sum(ga * (1 - ey * ey) + ea * ey * ey, axis=1)
                ma, mb, md = _vertex_matrix(lv, e, 0.0)
                qa = ma * md - mb * mb
                qb = Aa * md + Ad * ma - 2 * Ab * mb
                qc = Aa * Ad - Ab * Ab
                lam = (qb + np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa)
                jac, minv = 2.0 * lam, 1.0
            else:
                jac = 2.0 * np.sum((gv + E) / lv, axis=1)
                if self.drag == "sum":
                    minv = 1.0 / lv.sum(axis=1)
                elif self.drag == "half":
                    minv = 2.0 / lv.sum(axis=1)
                elif self.model == "st":
                    K = self._st_matrix(X, e, lv)
                    minv = 1.0 / max(float(np.linalg.eigvalsh(K).min()), 1e-300)
                else:
                    minv = 1.0 / _min_eig_vertex(lv, e, 0.0)
            rho = max(rho, float(np.max(jac * minv)))
            self._rho_parts["vertex"] = float(np.max(jac * minv))
            if self.Dm > 0 and E > 0:
                rho = max(rho, float(2.0 * self.Dm * E / np.min(N[tp.v_seg])))
                self._rho_parts["transfer"] = float(2.0 * self.Dm * E / np.min(N[tp.v_seg]))
        return rho


def _vertex_matrix(lv, e, cmu):
    # M = sum_i (l_i/2) [I + (c mu - 1) e_i e_i^T]
    w = 0.5 * lv
    k = cmu - 1.0
    a = np.sum(w * (1 + k * e[:, :, 0] ** 2), axis=1)
    b = np.sum(w * k * e[:, :, 0] * e[:, :, 1], axis=1)
    d = np.sum(w * (1 + k * e[:, :, 1] ** 2), axis=1)
    return a, b, d


def _solve_vertex(lv, e, cmu, F):
    a, b, d = _vertex_matrix(lv, e, cmu)
    det = a * d - b * b
    return np.column_stack([(d * F[:, 0] - b * F[:, 1]) / det,
                            (a * F[:, 1] - b * F[:, 0]) / det])


def _min_eig_vertex(lv, e, cmu):
    a, b, d = _vertex_matrix(lv, e, cmu)
    m, r = 0.5 * (a + d), np.sqrt(0.25 * (a - d) ** 2 + b * b)
    return np.maximum(m - r, 1e-300)


def check_state(t: float, y: np.ndarray, dyn: Dynamics, *, max_speed: float = 1e8):
    """Raise :class:`SimulationError` for a non-finite state or non-positive molecules."""
    if not np.all(np.isfinite(y)):
        bad = int(np.nonzero(~np.isfinite(y))[0][0])
        what = "position" if bad < dyn.coord else "molecules N"
        raise SimulationError("non-finite state", t=t, quantity=what, value=float(y[bad]))
    N = y[dyn.coord:]
    if len(N) and np.min(N) <= 0:
        raise SimulationError("molecules on a segment became non-positive (transfer too "
                              "strong for the segment length?)", t=t, quantity="min N",
                              value=float(np.min(N)))
