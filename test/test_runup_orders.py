"""The virtual run-up and order analysis of recordings with changing speed (no rclpy)."""

import json
import math

import numpy as np
import pytest

from gear_dynamics import bag, offline
from gear_dynamics.cli import main as cli
from gear_dynamics.dsp.orders import order_cuts
from gear_dynamics.model.engine import simulate
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.runup import run_up, RunupProfile

pytest.importorskip('mcap')
Z1 = 36


def test_order_cuts_recover_known_orders_through_a_run_up():
    """A signal of known order content, resampled to the mesh phase: amplitudes within 1 %."""
    fs = 20000.0
    t = np.arange(int(2.0 * fs)) / fs
    omega = 200.0 + 100.0 * t                         # pinion rad/s, a linear run-up
    phi = Z1 * (200.0 * t + 50.0 * t * t)
    dphi = Z1 * omega
    amps = {1: 10e-6, 2: 3e-6, 3: 1e-6}
    phases = {1: 0.3, 2: -1.1, 3: 2.0}
    x = sum(a * np.cos(k * phi + phases[k]) for k, a in amps.items())
    x_rate = sum(-a * k * dphi * np.sin(k * phi + phases[k]) for k, a in amps.items())
    cuts = order_cuts(t, x, x_rate, phi, Z1, orders=5, window_periods=16)
    assert len(cuts['speed_rad_s']) > 100
    speeds = np.array(cuts['speed_rad_s'])
    centre = 200.0 + 100.0 * np.array(cuts['t_s'])
    assert np.abs(speeds - centre).max() < 0.2                 # speed of each window, rad/s
    for k, a in amps.items():
        got = np.array(cuts['orders'][k])
        valid = np.isfinite(got)
        assert valid.sum() > 50
        assert np.abs(got[valid] / a - 1).max() < 0.01, k
        theta = np.array(cuts['phases'][k])[valid]           # against the mesh phase
        assert np.abs(np.angle(np.exp(1j * (theta - phases[k])))).max() < 0.01, k
    for k in (4,):                                    # an absent order: nothing there
        got = np.array(cuts['orders'][k])
        assert np.isfinite(got).any() and np.nanmax(np.abs(got)) < 0.01 * amps[3]


def test_the_resampling_kernel_reaches_the_phases_numpy_computes_for_the_grid():
    """phase_resample makes its windows' grid phases itself: the times it finds are numpy's
    np.interp at the grid numpy builds (first + 2 pi (w P + j / m)), bit for bit, through a
    speed ramp, for windows from the first and from further on."""
    from gear_dynamics.dsp.kernels import phase_resample
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(4e-5, 6e-5, 20000))
    phi = 2 * np.pi * (1500.0 * t + 400.0 * t ** 2)          # the mesh phase, accelerating
    x, x_rate = np.sin(phi), np.cos(phi) * 2 * np.pi * (1500.0 + 800.0 * t)
    periods, m = 16, 64
    base = np.arange(periods * m) / m
    first = float(np.ceil(phi[0] / (2 * np.pi)) * 2 * np.pi)
    for w0, count in ((0, 3), (5, 7)):
        grid = first + 2 * np.pi * (np.arange(w0, w0 + count)[:, None] * periods + base)
        tg, xg = np.empty(grid.size), np.empty(grid.size)
        phase_resample(phi, t, x, x_rate, first, w0, count, periods, base, tg, xg)
        assert np.array_equal(tg, np.interp(grid.ravel(), phi, t))
        assert np.abs(xg - np.sin(grid.ravel())).max() < 1e-3      # the Hermite's error


def test_orders_beyond_a_quarter_of_the_sampling_rate_are_not_reported():
    fs = 20000.0
    t = np.arange(int(0.5 * fs)) / fs
    phi = Z1 * 500.0 * t                                # mesh at 2865 Hz: order 2 is 5.7 kHz
    x = 1e-6 * np.cos(phi)
    cuts = order_cuts(t, x, -1e-6 * Z1 * 500.0 * np.sin(phi), phi, Z1)
    assert all(abs(v / 1e-6 - 1) < 1e-3 for v in cuts['orders'][1])
    assert all(v != v for k in (2, 3, 4, 5) for v in cuts['orders'][k])


@pytest.fixture(scope='module')
def slow_runup(tmp_path_factory):
    """A slow run-up through the anti-resonance of the default gear set."""
    d = tmp_path_factory.mktemp('runup')
    path = run_up(PhysicalParams(), RunupProfile(360.0, 450.0, 30.0, dwell=0.3), str(d))
    return path


def test_runup_recording_is_read_resimulated_and_analysed(slow_runup):
    rec = bag.read(slow_runup)
    assert rec.damage == '' and rec.summary
    r = offline.resimulate(rec)
    assert r['max_abs_dte_deviation_m'] == 0.0 and r['samples_compared'] > 60000
    a = offline.analyze(rec)
    assert a['spectrum']['mesh_hz'] is None               # the speed varies: no single spectrum
    # The window with the command is not a steady state; with a threshold below the ramp's
    # 0.8 % per window, no ramp window is.
    assert not next(w for w in a['windows'] if w['t_s'] <= 0.3 < w['t_s'] + w['window_s'])[
        'steady']
    strict = offline.analyze(rec, steady_change=0.005)['windows']
    steady = [w for w in strict if w['steady']]
    assert 0 < len(steady) < len(strict)
    assert all(w['t_s'] + w['window_s'] <= 0.31 or w['t_s'] >= 3.3 for w in steady)


def test_order_cut_minimum_sits_where_the_steady_state_sweep_puts_it(slow_runup):
    phys = PhysicalParams()
    a = offline.analyze(bag.read(slow_runup))
    speeds = np.array(a['orders']['speed_rad_s'])
    order1 = np.array(a['orders']['orders_m']['1'], dtype=float)
    ramp = (speeds > 365.0) & (speeds < 445.0)
    runup_min = speeds[ramp][np.argmin(order1[ramp])]
    params = phys.to_dimensionless(torque=96.25)
    per_rad_s = phys.scaling.omega_h(1.0)                 # omega_h per rad/s of pinion speed
    grid = np.arange(365.0, 445.0, 0.5)
    steady = [simulate(params, float(w * per_rad_s), transient_periods=200, periods=20).summary.A
              for w in grid]
    sweep_min = grid[int(np.argmin(steady))]
    assert abs(runup_min - sweep_min) <= 0.01 * sweep_min, (runup_min, sweep_min)


def test_runup_command_in_physical_units(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    gear:\n      khm1: 2.4e+8\n'
                      '    operating_point:\n      torque: 120\n')
    assert cli(['runup', '--params-file', str(params), '--from', '3600', '--to', '3900',
                '--rate', '600', '--dwell', '0.05', '--out', str(tmp_path / 'bags'),
                '--no-progress']) == 0
    out = capsys.readouterr().out
    assert 'x real time' in out and 'mesh 2160 -> 2340 Hz' in out
    path = out.split(':')[0]
    rec = bag.read(path)
    meta = rec.metadata
    assert meta['params_si']['khm1'] == 2.4e8 and meta['initial_torque'] == 120.0
    assert math.isclose(meta['initial_speed'], 3600 * 2 * math.pi / 60)
    assert cli(['analyze', path, '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result['orders']['speed_rad_s']) > 10


def test_runup_refuses_what_it_cannot_do(tmp_path, capsys):
    with pytest.raises(ParameterError, match='speed_rate'):
        RunupProfile(100.0, 200.0, 0.0)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    gear:\n      khm_1: 3.0e+8\n')
    assert cli(['runup', '--params-file', str(bad), '--from', '100', '--to', '200', '--rate',
                '100', '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'gear.khm_1' in err[0]


def test_compare_puts_two_run_ups_side_by_side(tmp_path, capsys):
    """The same gear set compares at 0 dB; a stiffer one moves the order-2 dip; disjoint
    speed ranges are one error line."""
    stiff = tmp_path / 'stiff.yaml'
    stiff.write_text('/**:\n  ros__parameters:\n    gear:\n      khm1: 2.4e+8\n')

    def runup(out, *extra, lo='2600', hi='3300'):
        assert cli(['runup', '--from', lo, '--to', hi, '--rate', '1400', '--dwell', '0.05',
                    '--out', str(tmp_path / out), '--no-progress', *extra]) == 0
        return capsys.readouterr().out.split(':')[0]

    a, b = runup('a'), runup('b', '--params-file', str(stiff))
    assert cli(['compare', a, a, '--json']) == 0
    same = json.loads(capsys.readouterr().out)
    assert same['orders']['1']['bins'] > 10 and same['orders']['1']['max_abs_db'] == 0.0
    png = tmp_path / 'cmp.png'
    assert cli(['compare', a, b, '--json', '--plot', str(png), '--bins', '20']) == 0
    diff = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10000 and len(diff['speed_rad_s']) == 20
    lo, hi = diff['overlap_rad_s']
    assert lo == pytest.approx(2600 * math.pi / 30, rel=0.01)
    assert diff['orders']['2']['rms_db'] > 1.0 and diff['orders']['A']['bins'] == 20
    far = runup('c', lo='4000', hi='4200')
    assert cli(['compare', a, far]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'no common speeds' in err[0]
