"""Virtual accelerometers: the bearing force through a modal housing, then the sensor.

Without modes a channel is the body's acceleration of the integrated state; with a mode its
steady response at a forcing frequency is the analytical FRF (within 1 %); the mesh-order
content follows the model's mesh force as the torque changes; the signal does not depend on
how the samples are cut into ticks; bandwidth, noise and sensitivity act as stated.
"""

import math

from batch_cuts import cut, slice_batch
from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.signal import sosfreqz

from gear_dynamics.model.geometry import mesh_hz
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.sensors import (
    Accelerometer,
    AccelerometerBank,
    accelerometers_from,
    DEFAULT_ACCELEROMETERS,
    HousingMode,
)

PHYS = PhysicalParams()
#: A mesh frequency of 2 kHz: 10 samples per mesh period at 20 kHz, so that a whole number of
#: periods is a whole number of samples (an exact DFT bin). Period-1, no impact.
F_MESH = 2000.0
SPEED = 2.0 * math.pi * F_MESH / PHYS.geometry.z1


def _steady(torque=96.25, config=None, speed=SPEED, seconds=0.3, keep=0.1):
    config = config or RealtimeConfig()
    v = VirtualGearPair(PHYS, speed, torque=torque, config=config)
    assert abs(mesh_hz(PHYS.geometry.z1, speed) - F_MESH) < 1e-9
    rate = config.sample_rate
    v.advance_to_index(int((seconds - keep) * rate), catch_up=False)
    return v, v.advance_to_index(int(seconds * rate), catch_up=False)


def _bin(x, f, rate):
    """The complex amplitude of x at f (a whole number of cycles in x)."""
    n = np.arange(x.size)
    return 2.0 * np.mean((x - x.mean()) * np.exp(-2j * np.pi * f * n / rate))


def test_without_modes_the_channel_is_the_body_acceleration_of_the_integrated_state():
    """Against central differences of the integrated velocities at a fine grid."""
    cfg = RealtimeConfig(sample_rate=400_000.0, substeps=1)
    _, b = _steady(config=cfg, seconds=0.06, keep=0.01)
    channels = (Accelerometer('p', 'pinion', (0.3, -0.2, 1.0)),
                Accelerometer('g', 'gear', (1.0, 0.5, 0.0)))
    out = AccelerometerBank(channels, PHYS, cfg.sample_rate).respond(b)
    s = PHYS.scaling
    velocity = b.state[:, 7:13] * s.length * s.omega_n
    fd = (velocity[2:] - velocity[:-2]) * (cfg.sample_rate / 2.0)
    for j, ch in enumerate(channels):
        cols = slice(0, 3) if ch.bearing == 'pinion' else slice(3, 6)
        want = fd[:, cols] @ np.array(ch.direction)
        got = out[1:-1, j]
        assert np.abs(got).max() > 1.0                         # m/s^2: a real vibration
        assert np.abs(got - want).max() <= 1e-3 * np.abs(want).max()


@pytest.mark.parametrize('f_ratio', [0.02, 0.1, 0.25])
@pytest.mark.parametrize('mode_hz', [1500.0, 5000.0])
def test_one_mode_answers_a_sinusoidal_force_with_the_analytical_frf(mode_hz, f_ratio):
    """Steady |a / F| and phase at f (up to a quarter of the sample rate) equal
    g s^2 / (s^2 + 2 zeta w s + w^2), within 1 % (measured: 0.8 % at worst, 5 kHz at f_s/4)."""
    rate = 20_000.0
    f = f_ratio * rate
    ch = Accelerometer('p', 'gear', (1.0, 0.0, 0.0), (HousingMode(mode_hz, 0.05, 0.25),))
    bank = AccelerometerBank((ch,), PHYS, rate)
    n = 4000
    t = np.arange(n) / rate
    force, rate_of = np.zeros((n, 6)), np.zeros((n, 6))
    force[:, 3] = 100.0 + 40.0 * np.sin(2 * np.pi * f * t + 0.3)
    rate_of[:, 3] = 40.0 * 2 * np.pi * f * np.cos(2 * np.pi * f * t + 0.3)
    out = bank.respond_to(np.arange(n), force, rate_of, np.zeros((n, 6)))[:, 0]
    keep = slice(n - 2000, None)                             # 50 ms: the start has decayed
    ratio = _bin(out[keep], f, rate) / _bin(force[keep, 3], f, rate)
    want = complex(ch.accelerance(f))
    assert abs(ratio / want - 1.0) < 0.01, (ratio, want)


@pytest.mark.parametrize('mode_hz', [1500.0, 2400.0, 6000.0])
def test_in_the_twin_one_mode_answers_the_bearing_force_with_the_analytical_frf(mode_hz):
    """|a / F_d| and its phase at mesh order 1 of the twin's bearing force (order 2 and up
    share their DFT bins with aliases of the higher mesh orders: the sinusoid test above)."""
    _, b = _steady()
    ch = Accelerometer('p', 'pinion', (0.0, 0.0, 1.0), (HousingMode(mode_hz, 0.05, 0.25),))
    bank = AccelerometerBank((ch,), PHYS, 20_000.0)
    out = bank.respond(b)[:, 0]
    keep = slice(200, None)                                   # the modes' start has decayed
    force = b.bearing_force[keep, 2]
    ratio = _bin(out[keep], F_MESH, 20_000.0) / _bin(force, F_MESH, 20_000.0)
    want = complex(ch.accelerance(F_MESH))
    assert abs(ratio / want - 1.0) < 0.01, (ratio, want)


def test_the_mesh_order_content_follows_the_mesh_force_with_torque():
    """The housing path is linear: a channel's mesh-order amplitude changes with the torque
    as the model's mesh force does (and that is no mere proportion to the torque)."""
    ch = DEFAULT_ACCELEROMETERS[0]
    amps = {}
    for torque in (60.0, 200.0):
        _, b = _steady(torque=torque)
        out = AccelerometerBank((ch,), PHYS, 20_000.0).respond(b)[200:, 0]
        amps[torque] = (abs(_bin(out, F_MESH, 20_000.0)),
                        abs(_bin(b.mesh_force[200:], F_MESH, 20_000.0)))
    accel_ratio = amps[200.0][0] / amps[60.0][0]
    force_ratio = amps[200.0][1] / amps[60.0][1]
    assert abs(accel_ratio / force_ratio - 1.0) < 0.01
    assert abs(force_ratio - 200.0 / 60.0) > 0.1 * (200.0 / 60.0)


@settings(max_examples=20, deadline=None)
@given(cuts=st.lists(st.integers(1, 400), min_size=1, max_size=12))
@example(cuts=[1])
@example(cuts=[199, 1, 1, 37])
def test_the_signal_does_not_depend_on_how_the_samples_are_cut_into_ticks(cuts):
    _, b = _steady(seconds=0.15, keep=0.1)
    channels = (Accelerometer('a', 'pinion', (0, 0, 1), (HousingMode(5000.0, 0.05, 0.25),
                                                           HousingMode(800.0, 0.2, -0.1)),
                              noise=0.5, bandwidth=4000.0, sensitivity=10.0),
                Accelerometer('b', 'gear', (1, 0, 0)))
    whole = AccelerometerBank(channels, PHYS, 20_000.0, seed=7).respond(b)
    bank = AccelerometerBank(channels, PHYS, 20_000.0, seed=7)
    parts = [bank.respond(piece) for piece in cut(b, cuts)]
    got = np.concatenate(parts)
    np.testing.assert_allclose(got, whole, rtol=1e-12, atol=1e-12 * np.abs(whole).max())


def test_bandwidth_noise_and_sensitivity_act_as_stated():
    _, b = _steady()
    plain = Accelerometer('a', 'pinion', (0, 0, 1), (HousingMode(5000.0, 0.05, 0.25),))
    lowpass = Accelerometer('a', 'pinion', (0, 0, 1), (HousingMode(5000.0, 0.05, 0.25),),
                            bandwidth=1500.0)
    volts = Accelerometer('a', 'pinion', (0, 0, 1), (HousingMode(5000.0, 0.05, 0.25),),
                          sensitivity=10.0)
    noisy = Accelerometer('a', 'pinion', (0, 0, 1), (HousingMode(5000.0, 0.05, 0.25),),
                          noise=2.0)
    rate = 20_000.0
    a = AccelerometerBank((plain,), PHYS, rate).respond(b)[:, 0]
    bank = AccelerometerBank((lowpass,), PHYS, rate)
    lp = bank.respond(b)[:, 0]
    _, h = sosfreqz(bank._state[0].sos, worN=[F_MESH], fs=rate)
    ratio = _bin(lp[400:], F_MESH, rate) / _bin(a[400:], F_MESH, rate)
    assert abs(ratio / h[0] - 1.0) < 1e-3
    v = AccelerometerBank((volts,), PHYS, rate).respond(b)[:, 0]
    np.testing.assert_allclose(v, a * 10e-3 / 9.80665, rtol=1e-12)
    assert volts.unit == 'V' and plain.unit == 'm/s^2'
    n1 = AccelerometerBank((noisy,), PHYS, rate, seed=3).respond(b)[:, 0] - a
    n2 = AccelerometerBank((noisy,), PHYS, rate, seed=3).respond(b)[:, 0] - a
    n3 = AccelerometerBank((noisy,), PHYS, rate, seed=4).respond(b)[:, 0] - a
    assert np.array_equal(n1, n2) and not np.allclose(n1, n3)
    assert abs(n1.std() / 2.0 - 1.0) < 0.05


def test_skipped_samples_restart_the_channels_at_rest():
    """A batch that does not follow the last one starts the modes at their static deflection:
    a constant force then gives no ringing (the node after a skip, a resumed replay)."""
    v = VirtualGearPair(PHYS, 0.0, torque=96.25)
    v.advance_to_index(20_000, catch_up=False)                 # settled at standstill
    b = v.advance_to_index(20_400, catch_up=False)
    bank = AccelerometerBank(DEFAULT_ACCELEROMETERS, PHYS, 20_000.0)
    assert np.abs(bank.respond(slice_batch(b, 0, 200))).max() < 1e-6
    assert np.abs(bank.respond(slice_batch(b, 300, 400))).max() < 1e-6


def test_channels_round_trip_and_refuse_bad_values_by_key():
    again = accelerometers_from([c.to_dict() for c in DEFAULT_ACCELEROMETERS])
    assert again == DEFAULT_ACCELEROMETERS
    with pytest.raises(ParameterError, match=r'accelerometers\.x\.bearing'):
        Accelerometer('x', 'shaft')
    with pytest.raises(ParameterError, match=r'accelerometers\.x\.direction'):
        Accelerometer('x', direction=(0, 0, 0))
    with pytest.raises(ParameterError, match=r'accelerometers\.x\.modes\.damping'):
        accelerometers_from([{'name': 'x', 'modes': [{'frequency': 1e3, 'damping': 0.0,
                                                      'gain': 1.0}]}])
    with pytest.raises(ParameterError, match=r'accelerometers\.x\.bandwidth'):
        AccelerometerBank((Accelerometer('x', bandwidth=12_000.0),), PHYS, 20_000.0)
    with pytest.raises(ParameterError, match='distinct'):
        accelerometers_from([{'name': 'x'}, {'name': 'x'}])
    with pytest.raises(ParameterError, match='accelerometers.names'):
        Accelerometer('2x')


def test_a_run_up_records_its_channels_and_a_replay_gives_them_again(tmp_path):
    """``runup`` records accel_samples (fields named after the channels) and accel_rms, and the
    channels in its metadata: the recording's twin, replayed, gives the same signals."""
    from gear_dynamics import bag
    from gear_dynamics.bag.layout import accelerometers_from_metadata
    from gear_dynamics.offline.runup import run_up, RunupProfile
    from gear_dynamics.offline.twin import recorded_events
    channels = (*DEFAULT_ACCELEROMETERS,
                Accelerometer('axial', 'pinion', (1, 0, 0), noise=0.3, bandwidth=6000.0))
    path = run_up(PHYS, RunupProfile(300.0, 360.0, 200.0, dwell=0.05), str(tmp_path),
                  accelerometers=channels, accelerometer_seed=11)
    rec = bag.read(path)
    assert accelerometers_from_metadata(rec.metadata) == (channels, 11)
    blocks = list(rec.accelerometer_samples(block=5000))
    assert len(blocks) > 1
    full = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    assert list(full) == ['t_ns', 'pinion_radial', 'gear_radial', 'axial']
    assert np.array_equal(full['t_ns'], rec.samples()['t_ns'])
    twin = rec.twin()
    again = twin.replay(recorded_events(rec), twin.grid.nearest(int(full['t_ns'][-1])))
    want = AccelerometerBank(channels, rec.gear_set(), twin.config.sample_rate,
                             11).respond(again)
    for j, name in enumerate(('pinion_radial', 'gear_radial', 'axial')):
        np.testing.assert_allclose(full[name], want[:, j], rtol=1e-12,
                                   atol=1e-12 * np.abs(want[:, j]).max())
    levels = rec.messages.get(rec.topic_of('accel_rms')) or [m for m in rec.stream('accel_rms')]
    assert len(levels) == rec.counts[rec.topic_of('dte')].count
    assert list(levels[-1][-1].name) == ['pinion_radial', 'gear_radial', 'axial']


def test_analyze_gives_each_channels_spectrum_and_order_cuts(tmp_path):
    """At a steady speed, a channel's mesh orders in the spectrum and in the order cuts agree
    with the transform of its samples; through a run-up, its order cuts are those of its
    samples against the exact mesh phase."""
    from gear_dynamics import bag
    from gear_dynamics.offline.analysis import analyze, tracked
    from gear_dynamics.offline.runup import run_up, RunupProfile
    from gear_dynamics.offline.twin import recorded_events
    steady = run_up(PHYS, RunupProfile(SPEED, SPEED, 1.0, dwell=0.25), str(tmp_path / 's'))
    rec = bag.read(steady, {'events'})
    result = analyze(rec)
    ch = result['accelerometers']['pinion_radial']
    assert ch['unit'] == 'm/s^2'
    order1 = next(o for o in ch['spectrum']['orders'] if o['order'] == 1)
    assert abs(order1['hz'] - F_MESH) < 2.0
    x = np.concatenate([b['pinion_radial'] for b in rec.accelerometer_samples()])
    direct = abs(_bin(x[-8000:], F_MESH, 20_000.0))
    assert abs(order1['amplitude'] / direct - 1.0) < 0.02
    cuts = ch['orders']
    assert 'orders' in cuts and 'A' in cuts and cuts['speed_rad_s']
    late = np.array(cuts['orders']['1'][len(cuts['orders']['1']) // 2:], dtype=float)
    assert np.all(np.abs(late / direct - 1.0) < 0.02)
    assert ch['rms'] == pytest.approx(float(np.sqrt(np.mean(x * x))), rel=1e-9)

    ramp = run_up(PHYS, RunupProfile(300.0, 380.0, 200.0, dwell=0.05), str(tmp_path / 'r'))
    rec = bag.read(ramp, {'events'})
    cuts = analyze(rec)['accelerometers']['gear_radial']['orders']
    twin = rec.twin()
    full = {k: np.concatenate([b[k] for b in rec.accelerometer_samples()])
            for k in ('t_ns', 'gear_radial')}
    again = twin.replay(recorded_events(rec), twin.grid.nearest(int(full['t_ns'][-1])))
    t = (again.t_ns - again.t_ns[0]) * 1e-9
    want = tracked(t, full['gear_radial'], None, again.mesh_phase, PHYS.geometry.z1)
    got_speed, want_speed = np.array(cuts['speed_rad_s']), np.array(want['speed_rad_s'])
    # On the ramp (in the dwells many windows share a speed: no speed tells them apart).
    lo, hi = want_speed.min(), want_speed.max()
    ramp = (got_speed > lo + 0.02 * (hi - lo)) & (got_speed < hi - 0.02 * (hi - lo))
    assert ramp.sum() > 20
    for k in ('1', '2'):
        w = np.interp(got_speed[ramp], want_speed, np.array(want['orders_m'][k], dtype=float))
        g = np.array(cuts['orders'][k], dtype=float)[ramp]
        assert np.nanmax(np.abs(g - w)) < 0.01 * np.nanmax(w), k


def test_analyze_plots_a_channel_and_names_the_channels_it_has(tmp_path, capsys):
    from gear_dynamics.cli import main as cli
    from gear_dynamics.offline.runup import run_up, RunupProfile
    path = run_up(PHYS, RunupProfile(300.0, 360.0, 300.0, dwell=0.02), str(tmp_path))
    png = tmp_path / 'a.png'
    assert cli(['analyze', path, '--plot', str(png), '--channel', 'gear_radial']) == 0
    assert png.stat().st_size > 10_000
    out = capsys.readouterr().out
    assert 'accelerometer gear_radial: rms' in out and 'm/s^2' in out
    assert cli(['analyze', path, '--plot', str(png), '--channel', 'nope']) == 2
    err = capsys.readouterr().err
    assert '--channel nope' in err and 'pinion_radial, gear_radial' in err


def test_calibrate_fits_the_gear_set_and_the_housing_to_a_noisy_accelerometer(tmp_path,
                                                                            capsys):
    """``calibrate --signal accel:NAME``: a run-up of a hidden gear set (khm1 +30 %, ch -30 %)
    seen through a hidden housing (4.2 kHz, gain 0.32) and a sensor with noise; fitted from
    the shipped parameter file, every hidden value within 3 %; the fitted file holds the
    housing (measured noise-free: exact to 1e-8 in 384 runs)."""
    import json
    import os

    import yaml

    from gear_dynamics.cli import main as cli
    from gear_dynamics.offline import calibrate as cal
    from gear_dynamics.offline.runup import run_up, RunupProfile
    from gear_dynamics.settings import params_file
    hidden = cal.with_values(PHYS, ['khm1', 'ch'], [PHYS.khm1 * 1.3, PHYS.ch * 0.7])
    channel = Accelerometer('pinion_radial', 'pinion', (0, 0, 1),
                            (HousingMode(4200.0, 0.05, 0.32),), noise=5.0)
    path = run_up(hidden, RunupProfile(280.0, 420.0, 140.0, dwell=0.05), str(tmp_path),
                  accelerometers=(channel,), accelerometer_seed=5)
    shipped = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           'config', 'sim_node.yaml')
    # The parameter file's channel has the rig sensor's noise: the fit compares the model's
    # channel without it, and the fitted file keeps it (a sensor property, not fitted).
    with open(shipped) as f:
        start = yaml.safe_load(f)
    start['/**']['ros__parameters']['accelerometers']['pinion_radial']['noise'] = 5.0
    start_file = tmp_path / 'start.yaml'
    start_file.write_text(yaml.safe_dump(start))
    out = tmp_path / 'fitted.yaml'
    assert cli(['calibrate', path, '--signal', 'accel:pinion_radial', '--fit',
                'gear.khm1,gear.ch,housing.frequency[0],housing.gain[0]', '--params-file',
                str(start_file), '--out', str(out), '--workers', '2', '--population', '6',
                '--generations', '10', '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    want = {'gear.khm1': hidden.khm1, 'gear.ch': hidden.ch, 'housing.frequency[0]': 4200.0,
            'housing.gain[0]': 0.32}
    got = {p['key']: p for p in result['parameters']}
    for key, value in want.items():
        assert got[key]['identified'], key
        assert abs(got[key]['value'] / value - 1.0) < 0.03, (key, got[key]['value'])
    fitted = params_file.load(str(out))
    (ch,), _ = params_file.accelerometer_channels(fitted)
    assert ch.name == 'pinion_radial' and ch.noise == 5.0
    assert ch.modes[0].frequency == pytest.approx(got['housing.frequency[0]']['value'])
    assert params_file.gear_set(fitted).khm1 == pytest.approx(got['gear.khm1']['value'])


def test_housing_keys_are_refused_where_they_mean_nothing(tmp_path, capsys):
    from gear_dynamics.cli import main as cli
    from gear_dynamics.offline import calibrate as cal
    from gear_dynamics.offline.runup import run_up, RunupProfile
    with pytest.raises(ParameterError, match=r'housing\.frequency\[k\]'):
        cal.fit_keys('housing.stiffness[0]')
    path = run_up(PHYS, RunupProfile(280.0, 420.0, 400.0, dwell=0.05), str(tmp_path))
    out = str(tmp_path / 'f.yaml')
    assert cli(['calibrate', path, '--fit', 'housing.gain[0]', '--out', out]) == 2
    assert '--signal accel:NAME' in capsys.readouterr().err
    assert cli(['calibrate', path, '--fit', 'housing.gain[1]', '--signal',
                'accel:gear_radial', '--out', out]) == 2
    assert 'gear_radial has 1' in capsys.readouterr().err
    assert cli(['calibrate', path, '--fit', 'gear.khm1', '--signal', 'accel:nope',
                '--out', out]) == 1                 # what the recording lacks
    assert "no channel 'nope' (channels: pinion_radial, gear_radial)" in \
        capsys.readouterr().err


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_rigs_accelerometer_in_a_bag_another_writer_wrote_is_read(tmp_path, storage):
    """``accel:NAME:TOPIC``: a rig's accelerometer batches (rosbags' Writer, both storages)."""
    from rig_bags import ACCEL_TOPIC, write_rig_bag

    from gear_dynamics import bag
    from gear_dynamics.offline.measurement import measurement
    t0 = 1_700_000_000 * 10**9
    t_ns = t0 + np.arange(2000) * 50_000
    values = np.sin(np.arange(2000) * 0.3) * 40.0
    write_rig_bag(tmp_path / 'rig', t0 + np.arange(3) * 10**6, [300.0] * 3, [90.0] * 3,
                  storage=storage, accel=(t_ns, values, 'case'))
    rec = bag.read(str(tmp_path / 'rig'))
    meas = measurement(rec, f'accel:case:{ACCEL_TOPIC}')
    assert meas.quantity == 'accel:case'
    assert np.array_equal(meas.t_ns, t_ns)
    np.testing.assert_allclose(meas.values, values, rtol=0, atol=1e-12)


def test_export_writes_every_full_rate_batch_a_row_per_sample(tmp_path):
    """accel_samples, encoder_samples, tachometer and bearing_samples: t_ns and a column per
    field, every sample once, as the reader gives them."""
    import csv

    from gear_dynamics import bag
    from gear_dynamics.offline.export import export, reading_for_export
    from gear_dynamics.offline.runup import run_up, RunupProfile
    path = run_up(PHYS, RunupProfile(300.0, 330.0, 300.0, dwell=0.02), str(tmp_path / 'r'))
    export(reading_for_export(bag.read, path), str(tmp_path / 'x'))
    rec = bag.read(path)
    for topic, fields in (('accel_samples', ['pinion_radial', 'gear_radial']),
                          ('encoder_samples', ['pinion', 'gear']), ('tachometer', ['pulse']),
                          ('bearing_samples', ['pinion_x', 'pinion_y', 'pinion_z', 'gear_x',
                                               'gear_y', 'gear_z'])):
        with open(tmp_path / 'x' / f'{topic}.csv', newline='') as f:
            rows = list(csv.reader(f))
        assert rows[0] == ['t_ns', *fields], topic
        want = {k: np.concatenate([b[k] for b in rec.point_samples(topic)])
                for k in ['t_ns', *fields]}
        assert len(rows) - 1 == want['t_ns'].size > 10, topic
        got = np.array([r[1:] for r in rows[1:]], dtype=float)
        assert np.array_equal(np.array([int(r[0]) for r in rows[1:]]), want['t_ns']), topic
        for j, k in enumerate(fields):
            np.testing.assert_array_equal(got[:, j], want[k])
