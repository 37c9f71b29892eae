import numpy as np
import pytest

from gear_dynamics.model.steady_state import detect_period, Regime
from gear_dynamics.study.sweep import parse_range, RunSettings, sweep

FAST = RunSettings(transient_periods=150, periods=30)


def test_parse_range_includes_stop():
    np.testing.assert_allclose(parse_range('0.5:1.5:0.25'), [0.5, 0.75, 1.0, 1.25, 1.5])
    assert len(parse_range('0.5:1.5:0.005')) == 201


def test_continuation_shows_hysteresis(light):
    """Up and down sweeps through the jump near omega_h = 1.15 land on different branches."""
    p = light.replace(k_hm1=2.0)
    omegas = np.arange(1.10, 1.2501, 0.01)
    pts = sweep(p, omegas, direction='both', settings=FAST, workers=2)
    up = {round(q.state.omega_h, 3): q.state for q in pts if q.direction == 'up'}
    down = {round(q.state.omega_h, 3): q.state for q in pts if q.direction == 'down'}
    assert set(up) == set(down) == {round(w, 3) for w in omegas}
    differ = [w for w in up if abs(up[w].A - down[w].A) > 0.1 * max(up[w].A, down[w].A)]
    assert differ, 'no hysteresis found'
    # Each band of disagreement is a hysteresis loop: the two branches agree on both sides of
    # it, and inside it one branch lies above the other throughout (no crossing).
    grid = sorted(up)
    index = [grid.index(w) for w in sorted(differ)]
    bands, band = [], [index[0]]
    for i in index[1:]:
        if i == band[-1] + 1:
            band.append(i)
        else:
            bands.append(band)
            band = [i]
    bands.append(band)
    for band in bands:
        assert band[0] > 0 and band[-1] < len(grid) - 1, (band, differ)   # closed on both sides
        signs = {np.sign(up[grid[i]].A - down[grid[i]].A) for i in band}
        assert len(signs) == 1, (band, differ)


def test_independent_points_parallel_equal_serial(light):
    omegas = np.linspace(0.6, 1.4, 9)
    serial = sweep(light, omegas, continuation=False, settings=FAST, workers=1)
    parallel = sweep(light, omegas, continuation=False, settings=FAST, workers=2)
    assert [p.state.A for p in serial] == [p.state.A for p in parallel]
    assert [p.state.omega_h for p in serial] == pytest.approx(omegas)


def test_continuation_first_point_equals_independent_point(light):
    cont = sweep(light, [0.8, 0.9], settings=FAST, workers=1)
    ind = sweep(light, [0.8, 0.9], continuation=False, settings=FAST, workers=1)
    assert cont[0].state.A == ind[0].state.A
    assert cont[0].state.regime in (Regime.SINGLE, Regime.NONE)


def test_progress_reports_every_point(light):
    seen = []
    sweep(light, [0.9, 1.0, 1.1], direction='both', settings=FAST, workers=2,
          progress=seen.append)
    assert sum(seen) == 6


def test_detect_period():
    x = np.tile([1.0, 2.0, 3.0], 10)
    assert detect_period(x) == 3
    assert detect_period(np.full(20, 0.7)) == 1
    assert detect_period(np.random.default_rng(0).normal(size=64)) == 0


def test_unbounded_response_is_flagged_not_reported_as_a_number():
    """Heavy load, k_hm1 = 0.5: a parametric instability near omega_h = 1.01 (Figure 6a).

    The unbounded branch is reached by continuation from below (from rest at 0.95 the sweep
    stays on a bounded branch: both coexist)."""
    from gear_dynamics.model.presets import preset
    pts = sweep(preset('paper-heavy').replace(k_hm1=0.5), np.round(np.arange(0.85, 1.0151, 0.01),
                                                                    4), workers=1)
    last = pts[-1].state
    assert last.diverged and last.A == float('inf') and last.regime == Regime.DOUBLE
    assert all(np.isfinite(p.state.A) and not p.state.diverged for p in pts[:-1])
    assert pts[-2].state.A > 100                   # the steep climb before it diverges
