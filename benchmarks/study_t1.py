"""The sub-frame T1 estimators on SYNTHETIC signed-length series with a known instant.

Each series: the old film's signed length ``-r (t1 - t)**power`` before the T1 (r px per frame;
power 1 is the steady, quasi-static shrink), the new film ``ratio * r * tau (1 - exp(-(t -
t1)/tau))`` after it (tau = 2.5 frames: several times faster than the shrink and slowing at
once), Gaussian noise on every length, the T1 phase uniform within a frame. For each case the
mean and rms error (frames) of:

* ``interpolation``: the zero crossing between the last pre-T1 and the first post-T1 length
  (the method before session 8);
* ``2-point line``: the line through the last two pre-T1 lengths (session 8's first version);
* ``find_t1``: what :func:`pipeline.t1.find_t1` does now (:func:`pipeline.t1.old_film_zero`:
  least squares over four, the last two where curved, the interpolation where too noisy).

Usage: ``.venv/bin/python benchmarks/study_t1.py [--n N]`` (default 600 series per case). The
table in docs/extraction.md ("Session 8") was made with this script.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = [  # (rate px/frame, noise px, growth ratio, power of the approach)
    (3.0, 0.1, 6, 1.0), (1.0, 0.1, 6, 1.0), (1.0, 0.3, 6, 1.0), (0.3, 0.3, 6, 1.0),
    (20.0, 1.0, 6, 1.0), (1.0, 0.3, 2, 1.0), (3.0, 0.1, 2, 1.0),
    (4.0, 0.1, 6, 0.7), (4.0, 0.1, 6, 1.3), (4.0, 0.1, 6, 0.5),
]


def series(tc, rate, noise, ratio, power, rng, n=45):
    f = np.arange(n)
    d = np.abs(f - tc)
    s = np.where(f < tc, -rate * d ** power, ratio * rate * 2.5 * (1 - np.exp(-d / 2.5)))
    return f, np.where(f < tc, "pre", "post"), s + rng.normal(0.0, noise, n)


def estimates(f, ph, s, tc):
    from pipeline.t1 import find_t1

    k = int(np.floor(tc))  # last pre-T1 frame
    interp = k - s[k] / (s[k + 1] - s[k]) if s[k + 1] > s[k] else k + 1.0
    rate = s[k] - s[k - 1]
    two = k - s[k] / rate if rate > 0 else interp
    lo, hi = k, k + 1
    return (float(np.clip(interp, lo, hi)), float(np.clip(two, lo, hi)),
            find_t1(f, ph, s).time_frames)


def main(argv) -> int:
    n = int(argv[argv.index("--n") + 1]) if "--n" in argv else 600
    print("all series SYNTHETIC; mean / rms error of the T1 instant, frames;", n, "series each")
    print("| rate px/frame | noise px | growth / shrink | approach | interpolation | "
          "2-point line | find_t1 |")
    print("|---|---|---|---|---|---|---|")
    for rate, noise, ratio, power in CASES:
        rng = np.random.default_rng(1)
        e = []
        for _ in range(n):
            tc = 15 + rng.uniform(0.01, 0.99)
            f, ph, s = series(tc, rate, noise, ratio, power, rng)
            e.append(np.array(estimates(f, ph, s, tc)) - tc)
        e = np.array(e)
        cells = " | ".join(f"{m:+.2f} / {r:.3f}" for m, r in
                           zip(e.mean(axis=0), np.sqrt((e ** 2).mean(axis=0)), strict=True))
        shape = "steady" if power == 1 else f"(t1 - t)^{power:g}"
        print(f"| {rate:g} | {noise:g} | {ratio:g} | {shape} | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
