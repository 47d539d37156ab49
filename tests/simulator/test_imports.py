import subprocess
import sys


def test_simulator_imports_without_heavy_deps():
    code = (
        "import sys, simulator\n"
        "bad = {'cv2', 'lmfit', 'matplotlib', 'pandas'} & {m.split('.')[0] for m in sys.modules}\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bad_run_options_and_degenerate_pins_are_refused():
    """Independent audit (session 6): each of these was accepted and then ran forever,
    integrated backwards, or failed deep inside numpy."""
    import pytest

    import simulator as sim

    for kw, match in ((dict(t_end=float("inf")), "t_end"), (dict(t_max=-1.0), "t_max"),
                      (dict(snapshot_times=[float("nan")]), "snapshot_times")):
        with pytest.raises(ValueError, match=match):
            sim.simulate("ds", **kw)
    with pytest.raises(ValueError, match="distinct pins"):
        sim.Geometry.from_pins([[0, 0]] * 4)
    with pytest.raises(ValueError, match="distinct pins"):
        sim.Geometry.from_pins([[0, 0], [0, 0], [2, -0.5], [2, 0.5]])
    with pytest.raises(ValueError, match="mu_hat"):
        sim.Params(mu_hat=True)


def test_time_to_fraction_needs_a_final_length_for_a_truncated_run():
    import pytest

    import simulator as sim

    r = sim.simulate("vf", t_end=0.1)
    assert not r.reached_equilibrium
    with pytest.raises(ValueError, match="before equilibrium"):
        r.time_to_fraction(0.5)
    lf = sim.Geometry().l1_equilibrium_estimate()
    full = sim.simulate("vf")
    t_trunc = r.time_to_fraction(0.3, l1_final=lf)
    assert abs(t_trunc - full.time_to_fraction(0.3)) < 0.01


def test_a_far_too_stiff_run_stops_with_a_clear_error(monkeypatch):
    """mu_hat = 1e-8 used to run for hours; the work cap (here lowered so that the test is
    quick) ends it with a SimulationError that says why."""
    import pytest

    import simulator as sim
    import simulator.integrate as integ

    monkeypatch.setattr(integ, "MAX_RHS", 20_000)
    with pytest.raises(sim.SimulationError, match="too stiff"):
        sim.simulate("vfst", sim.Params(mu_hat=1e-8), t_end=0.5)
