"""Cross-check of the ``vf`` model against Surface Evolver (string model, motion by curvature).

Surface Evolver (Debian package ``evolver-nox``) in the string model with
``area_normalization`` moves each vertex with velocity = force / (half the length of its
adjacent edges): at interior points this is v_n = -K (our VF interior discretisation), at the
two triple junctions it is our ``vertex_drag="half"``. With a fixed scale factor ``m dt`` one
``g`` iteration is an explicit Euler step of length dt in units of T_lambda (gamma = lambda = 1,
lengths in d1), so the time scales map one-to-one.

Usage: ``.venv/bin/python benchmarks/evolver/cross_check.py [--h 0.02] [--dt 2e-5]``.
Prints t80 and l1 at a few times for Surface Evolver and for our vf (``half`` and ``normal``).
Needs the ``evolver`` (or ``evolver-nox-d``) binary on PATH; exits with code 2 otherwise.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def evolver_binary() -> str | None:
    for name in ("evolver-nox-d", "evolver"):
        p = shutil.which(name)
        if p:
            return p
    return None


def datafile(w: float, l0: float, h: float, dt: float, n_out: int, every: int) -> str:
    pins = [(-w / 2, -0.5), (-w / 2, 0.5), (w / 2, -0.5), (w / 2, 0.5)]
    verts = [(-l0 / 2, 0.0), (l0 / 2, 0.0)]
    nodes = pins + verts  # ids 1..6
    ends = [(5, 6), (5, 1), (5, 2), (6, 3), (6, 4)]
    vlines = [f"{i + 1} {x:.15g} {y:.15g}" + (" fixed" if i < 4 else "")
              for i, (x, y) in enumerate(nodes)]
    elines = []
    nid = len(nodes)
    for a, b in ends:
        pa, pb = np.array(nodes[a - 1]), np.array(nodes[b - 1])
        n = max(1, int(round(np.linalg.norm(pb - pa) / h)))
        chain = [a]
        for k in range(1, n):
            nid += 1
            x, y = pa + (pb - pa) * k / n
            vlines.append(f"{nid} {x:.15g} {y:.15g}")
            chain.append(nid)
        chain.append(b)
        for u, v in zip(chain[:-1], chain[1:], strict=True):
            elines.append(f"{len(elines) + 1} {u} {v}")
    cmds = f"""
read
area_normalization
m {dt:.10g}
for ( inx := 1 ; inx <= {n_out} ; inx += 1 ) {{
  g {every};
  l {1.5 * h:.10g};
  t {0.5 * h * 0.999:.10g};
  foreach vertex vv where valence == 3 do printf "V %d %.15g %.15g\\n", inx, vv.x, vv.y;
}}
quit
"""
    return ("STRING\nSPACE_DIMENSION 2\n\nvertices\n" + "\n".join(vlines) + "\n\nedges\n"
            + "\n".join(elines) + "\n" + cmds)


def run_evolver(w, l0, h, dt, t_end, every=50):
    exe = evolver_binary()
    if exe is None:
        raise FileNotFoundError("Surface Evolver not found (apt-get install evolver-nox)")
    n_out = int(math.ceil(t_end / (dt * every)))
    with tempfile.TemporaryDirectory() as d:
        fe = Path(d) / "t1.fe"
        fe.write_text(datafile(w, l0, h, dt, n_out, every))
        out = subprocess.run([exe, "-x", str(fe)], capture_output=True, text=True,
                             stdin=subprocess.DEVNULL, timeout=600).stdout
    rows = {}
    for line in out.splitlines():
        if line.startswith("V "):
            _, i, x, y = line.split()
            rows.setdefault(int(i), []).append((float(x), float(y)))
    t, l1 = [0.0], [l0]
    for i in sorted(rows):
        v = rows[i]
        if len(v) == 2:
            t.append(i * every * dt)
            l1.append(math.dist(v[0], v[1]))
    return np.array(t), np.array(l1)


def t_frac(t, l1, p, lf):
    i = int(np.nonzero(l1 >= p * lf)[0][0])
    return float(t[i - 1] + (p * lf - l1[i - 1]) * (t[i] - t[i - 1]) / (l1[i] - l1[i - 1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--h", type=float, default=0.02)
    ap.add_argument("--dt", type=float, default=2e-5)
    ap.add_argument("--t-end", type=float, default=3.0)
    args = ap.parse_args(argv)
    if evolver_binary() is None:
        print("Surface Evolver not on PATH (apt-get install evolver-nox)")
        return 2
    import simulator as sim

    w, l0 = math.sqrt(3), 0.05
    lf = w - 1 / math.sqrt(3)
    te, le = run_evolver(w, l0, args.h, args.dt, args.t_end)
    print(f"Surface Evolver (h={args.h}, dt={args.dt}): l1(t_end={te[-1]:.3f}) = {le[-1]:.6f}, "
          f"t50 = {t_frac(te, le, 0.5, lf):.5f}, t80 = {t_frac(te, le, 0.8, lf):.5f}")
    for drag in ("half", "normal"):
        r = sim.simulate("vf", sim.Params(seg_length=args.h, vertex_drag=drag, rtol=1e-5))
        print(f"foamt1 vf vertex_drag={drag:6s} (h={args.h}): t50 = {r.time_to_fraction(0.5):.5f}"
              f", t80 = {r.time_to_fraction(0.8):.5f}; max |l1 - l1_SE| on [0, {te[-1]:.2f}] = "
              f"{np.max(np.abs(r.l1_at(te) - le)):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
