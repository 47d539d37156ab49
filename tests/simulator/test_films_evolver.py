"""Cross-check of vf against Surface Evolver; runs only where ``evolver-nox`` is installed
(``apt-get install -y evolver-nox``), otherwise skipped."""

import importlib.util
import math
from pathlib import Path

import pytest

import simulator as sim

_path = Path(__file__).resolve().parents[2] / "benchmarks" / "evolver" / "cross_check.py"
_spec = importlib.util.spec_from_file_location("evolver_cross_check", _path)
cc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cc)


@pytest.mark.skipif(cc.evolver_binary() is None, reason="Surface Evolver not installed")
def test_vf_matches_surface_evolver_motion_by_curvature():
    w, l0, h = math.sqrt(3), 0.05, 0.04
    lf = w - 1 / math.sqrt(3)
    t, l1 = cc.run_evolver(w, l0, h, 1e-4, 0.5)
    t80_se = cc.t_frac(t, l1, 0.8, lf)
    r = sim.simulate("vf", sim.Params(seg_length=h, vertex_drag="half", rtol=1e-5))
    # same discretisation class (area normalisation = "half" vertex drag): within 3 %
    assert abs(r.time_to_fraction(0.8) / t80_se - 1) < 0.03
    # and the curves agree pointwise to a few per cent of l1_final
    assert max(abs(a - b) for a, b in zip(r.l1_at(t), l1, strict=True)) < 0.03 * lf
