"""Condition monitoring of a rig's own signals: its accelerometer on its own tachometer.

Rig bags written by rosbags' Writer from twin runs (``rig_runs``): a housing accelerometer with
a mode, noise and a sensor band at 40 kHz, in batches or one Imu a sample, a 10-per-rev
tachometer with 2 us of timing jitter as one TimeReference a pulse, the speed ramped over 5 s
and then drifting +-3 %; healthy, a 15 % and a 30 % crack on pinion tooth 7. The indicators
from the rig's tachometer agree with those from the twin's own angle on the same samples, name
the same tooth, rank the cracks, and a dropped or a spurious pulse hardly moves them.
"""

import json

from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rig_bags import write_condition_bag, write_mixed_rig_bag
from rig_runs import jittered, PER_REV, rig_run, T0_NS

from gear_dynamics.bag.reader import read
from gear_dynamics.cli import main
from gear_dynamics.dsp.angle import clean_pulses, ShaftAngle, TWO_PI
from gear_dynamics.offline.rig_condition import condition_on, speed_stretches
from gear_dynamics.offline.rig_signals import (
    angle_reference,
    AngleReference,
    signal_source,
)

# One worker builds the module's rig runs once (make test runs with --dist loadgroup).
pytestmark = pytest.mark.xdist_group('rig_condition')

SIGNAL = 'accel:/rig/daq.housing'
ANGLE = f'tach:/rig/tach:{PER_REV}'
LOSSES = (0.0, 0.15, 0.30)
KEYS = ('ser', 'fm4', 'na4')


# ----------------------------------------------------------------------------- the pulses


def _pulse_train(n: int = 400, per_rev: int = 10, speed: float = 350.0) -> np.ndarray:
    """Pulse times (ns) of a shaft whose speed drifts 3 % over the train."""
    k = np.arange(n)
    rev = TWO_PI / per_rev / speed
    return np.round(1e9 * rev * k * (1 + 0.03 * np.sin(k / n * np.pi))).astype(np.int64)


@settings(max_examples=60, deadline=None)
@given(st.integers(5, 390), st.integers(5, 390), st.floats(0.1, 0.9))
@example(100, 200, 0.5)
@example(5, 7, 0.1)
@example(300, 298, 0.9)
def test_a_missing_pulse_is_bridged_and_a_spurious_one_dropped(missing: int, extra: int,
                                                              where: float) -> None:
    # A spurious pulse inside the gap of a missing one is a mistimed pulse, not told apart.
    assume(abs(extra - missing) > 1)
    t = _pulse_train()
    spurious = t[extra] + int(where * (t[extra + 1] - t[extra]))
    damaged = np.sort(np.append(np.delete(t, missing), spurious))
    p = clean_pulses(damaged, 10)
    assert (p.bridged, p.dropped) == (1, 1)
    assert p.t_ns.size == t.size
    assert np.array_equal(p.number, np.arange(t.size))
    # The bridged pulse lies midway between its neighbours: within the speed's change there.
    assert abs(p.t_ns[missing] - t[missing]) < 0.01 * (t[missing + 1] - t[missing - 1])
    others = np.delete(np.arange(t.size), missing)
    assert np.array_equal(p.t_ns[others], t[others])


def test_numbered_pulses_fill_their_gaps_exactly() -> None:
    t = _pulse_train(50)
    k = np.arange(50) + 1234
    keep = np.delete(np.arange(50), [7, 8, 30])
    p = clean_pulses(t[keep], 10, number=k[keep])
    assert p.bridged == 3 and p.dropped == 0
    assert np.array_equal(p.number, np.arange(50))
    assert np.all(np.abs(p.t_ns - t) < 0.02 * np.diff(t).mean())


def test_the_fitted_angle_follows_a_drifting_speed_through_jitter() -> None:
    # Angle(t) of a shaft at 350 rad/s drifting +-3 %; pulses with 2 us of jitter.
    t = np.linspace(0.0, 2.0, 400_001)
    theta = 350.0 * t + 0.03 * 350.0 / np.pi * (1 - np.cos(np.pi * t))
    k = np.arange(1, int(theta[-1] / (TWO_PI / 10)))
    exact = np.round(1e9 * np.interp(TWO_PI * k / 10, theta, t)).astype(np.int64)
    pulses = clean_pulses(jittered(exact), 10)
    q = np.round(1e9 * t[(t > 0.1) & (t < 1.9)]).astype(np.int64)
    truth = np.interp(q * 1e-9, t, theta) - TWO_PI * k[0] / 10
    error = {fit: np.sqrt(np.mean((ShaftAngle.from_pulses(pulses, fit=fit).at(q) - truth) ** 2))
             for fit in (3, 21)}
    assert error[21] < 0.5 * error[3]              # the fit takes out most of the jitter
    assert error[21] < 3e-4                        # rad: 2 us at 350 rad/s is 7e-4


def test_an_encoder_angle_is_unwrapped_and_read_in_its_direction_of_rotation() -> None:
    t_ns = np.arange(0, 200_000_000, 1_000_000)
    true = -300.0 * t_ns * 1e-9                     # turning backwards
    wrapped = np.angle(np.exp(1j * true))
    a = ShaftAngle.from_encoder(t_ns, wrapped, np.full(t_ns.size, -300.0))
    q = t_ns[10:-10] + 500_000
    assert a.at(q) - a.at(q[:1]) == pytest.approx(300.0 * (q - q[0]) * 1e-9, abs=1e-9)
    _, speed = a.speeds()
    assert speed == pytest.approx(300.0)


# ----------------------------------------------------------------------------- rig bags


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Healthy, 15 % and 30 % cracked runs and their rig bags (batches, MCAP)."""
    d = tmp_path_factory.mktemp('rig_condition')
    out = {}
    for loss in LOSSES:
        run = rig_run(loss, seconds=10.0, ramp_s=5.0)          # a 5 s ramp, then +-3 %
        pulses = jittered(run.pulses_ns)
        bag = d / f'crack_{int(loss * 100)}'
        write_condition_bag(bag, run.t_ns, run.accel, pulses)
        out[loss] = (run, pulses, str(bag))
    return out


def _condition(bag: str, *extra: str, capsys) -> dict:
    code = main(['condition', bag, '--signal', SIGNAL, '--angle', ANGLE, '--json', *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)[0]


def _exact(bag: str, run, pulses) -> dict:
    """The section on the twin's own pinion angle (phi / Z1), on the samples the tach's took.

    The rigid rotation, as the twin's own TSA takes it: the tachometer's fit follows the
    rotation and not the shaft's torsional vibration (which a 10-per-rev tachometer cannot
    resolve), so that is what it is checked against.
    """
    rec = read(bag, set())
    reference = angle_reference(rec, ANGLE)
    stretches, _ = speed_stretches(reference)
    # The tachometer's zero is its first pulse: the exact angle is counted from there too.
    zero = TWO_PI * run.pulse_number[0] / PER_REV
    t = (run.t_ns - run.t_ns[0]) * 1e-9
    rigid = run.phase / run.phys.geometry.z1
    exact = AngleReference(ShaftAngle(run.t_ns, rigid - zero, np.gradient(rigid, t)),
                           'pinion', 'exact', {})
    return condition_on(rec, signal_source(rec, SIGNAL), exact, run.phys, stretches=stretches)


def test_the_rigs_tachometer_gives_the_exact_angles_indicators(runs, capsys) -> None:
    for loss, (run, pulses, bag) in runs.items():
        tach = _condition(bag, capsys=capsys)
        exact = _exact(bag, run, pulses)
        assert tach['angle']['pulses'] > 300 and tach['angle']['bridged'] == 0
        assert tach['speed_rad_s']['band'] == 0.05
        for key in KEYS:
            assert tach['pinion'][key] == pytest.approx(exact['pinion'][key], rel=0.02), \
                (loss, key)
        assert tach['pinion']['tsa_peak_tooth'] == exact['pinion']['tsa_peak_tooth'], loss
        assert tach['pinion']['revolutions'] > 200 and tach['gear']['revolutions'] > 200


def test_ser_ranks_healthy_light_and_heavy_cracks(runs, capsys) -> None:
    ser = [_condition(runs[loss][2], capsys=capsys)['pinion']['ser'] for loss in LOSSES]
    assert ser[0] < ser[1] < ser[2]
    assert ser[2] > 2 * ser[0]


def test_a_dropped_and_a_spurious_pulse_hardly_move_ser(runs, tmp_path, capsys) -> None:
    run, pulses, bag = runs[0.30]
    # In the stretch averaged (after the ramp): pulse 3500 lost, one extra after pulse 3800.
    assert pulses[3500] > run.t_ns[0] + 6e9
    damaged = np.delete(pulses, 3500)
    damaged = np.sort(np.append(damaged, (damaged[3800] + damaged[3801]) // 2 + 70_000))
    other = tmp_path / 'damaged'
    write_condition_bag(other, run.t_ns, run.accel, damaged)
    clean = _condition(bag, capsys=capsys)
    hurt = _condition(str(other), capsys=capsys)
    assert (hurt['angle']['bridged'], hurt['angle']['dropped']) == (1, 1)
    assert hurt['pinion']['ser'] == pytest.approx(clean['pinion']['ser'], rel=0.02)
    assert any('bridged' in n for n in hurt['notes'])


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_an_imu_a_sample_reads_as_its_batches_do(storage, tmp_path, capsys) -> None:
    run = rig_run(0.30, seconds=2.5, sample_rate=20000.0)
    pulses = jittered(run.pulses_ns)
    batch, imu = tmp_path / 'batch', tmp_path / 'imu'
    write_condition_bag(batch, run.t_ns, run.accel, pulses, storage=storage)
    write_condition_bag(imu, run.t_ns, run.accel, pulses, form='imu', storage=storage)
    a = _condition(str(batch), capsys=capsys)
    code = main(['condition', str(imu), '--signal', 'accel:/rig/imu.linear_acceleration.z',
                 '--angle', ANGLE, '--json'])
    out = capsys.readouterr()
    assert code == 0, out.err
    b = json.loads(out.out)[0]
    assert b['sampling']['rate_hz'] == pytest.approx(20000.0, rel=1e-6)
    assert b['unit'] == 'm/s^2'
    for key in KEYS:
        assert b['pinion'][key] == pytest.approx(a['pinion'][key], rel=1e-9)


# ----------------------------------------------------------------------------- bad input


def _fails(argv, capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1 and 'Traceback' not in err, err
    return err


def test_bad_rig_input_is_one_line_each(runs, tmp_path, capsys) -> None:
    run, pulses, bag = runs[0.0]
    base = ['condition', bag]
    # An accelerometer topic of an unsupported type: the tachometer.
    err = _fails(base + ['--signal', 'accel:/rig/tach', '--angle', ANGLE], capsys)
    assert 'TimeReference' in err and 'not an accelerometer' in err
    # A tachometer without its pulses per revolution, an encoder on a tachometer topic.
    err = _fails(base + ['--signal', SIGNAL, '--angle', 'tach:/rig/tach'], capsys)
    assert 'tach:/rig/tach:N' in err
    err = _fails(base + ['--signal', SIGNAL, '--angle', 'encoder:/rig/tach'], capsys)
    assert 'not an encoder' in err
    err = _fails(base + ['--signal', SIGNAL], capsys)
    assert '--angle' in err
    # A rate below four samples a mesh period: 2 kHz against a ~2.1 kHz mesh.
    slow = tmp_path / 'slow'
    write_condition_bag(slow, run.t_ns[::20], run.accel[::20], pulses)
    err = _fails(['condition', str(slow), '--signal', SIGNAL, '--angle', ANGLE], capsys)
    assert 'samples a mesh period' in err and '2000 Hz' in err
    # A bag with the tachometer but no accelerometer.
    only_tach = tmp_path / 'tach_only'
    write_mixed_rig_bag(only_tach, [T0_NS], [350.0], [96.25], pulses_ns=pulses)
    err = _fails(['condition', str(only_tach), '--signal', 'accel:/rig/daq.housing',
                  '--angle', ANGLE], capsys)
    assert "no topic '/rig/daq'" in err


def test_a_tachometer_that_stops_leaves_the_rest_analysed(runs, tmp_path, capsys) -> None:
    run, pulses, _ = runs[0.15]
    stopped = tmp_path / 'stopped'
    write_condition_bag(stopped, run.t_ns, run.accel, pulses[pulses < run.t_ns[0] + 8.5e9])
    s = _condition(str(stopped), capsys=capsys)
    assert s['left_out']['outside_angle_samples'] > 1.0 * 40000
    assert any('stops' in n for n in s['notes'])
    assert s['pinion']['revolutions'] > 100


def test_an_encoder_on_the_rig_gives_the_tachometers_indicators(tmp_path, capsys) -> None:
    run = rig_run(0.30, seconds=3.0, sample_rate=20000.0)
    pulses = jittered(run.pulses_ns)
    bag = tmp_path / 'enc'
    # A 2 kHz encoder of the pinion, wrapped to (-pi, pi], with its velocity.
    t = (run.t_ns - run.t_ns[0]) * 1e-9
    every = slice(None, None, 10)
    wrapped = np.angle(np.exp(1j * run.angle[every]))
    write_condition_bag(bag, run.t_ns, run.accel, pulses,
                        encoder=(run.t_ns[every], wrapped, np.gradient(run.angle, t)[every]))
    tach = _condition(str(bag), capsys=capsys)
    code = main(['condition', str(bag), '--signal', SIGNAL, '--angle',
                 'encoder:/drive/joint_states', '--json'])
    out = capsys.readouterr()
    assert code == 0, out.err
    enc = json.loads(out.out)[0]
    assert enc['angle']['kind'] == 'encoder' and enc['angle']['shaft'] == 'pinion'
    for key in KEYS:
        assert enc['pinion'][key] == pytest.approx(tach['pinion'][key], rel=0.03), key
    err = _fails(['condition', str(bag), '--signal', SIGNAL, '--angle',
                  'encoder:/drive/joint_states:gear'], capsys)
    assert "position of 'gear'" in err and 'pinion' in err


def test_the_twin_of_a_rig_bag_gives_condition_indicators(tmp_path, capsys) -> None:
    """A twin that follows a rig's measured inputs logs an event per input: steadiness is read
    from its speed and load, so its condition indicators are computed, not refused."""
    t = T0_NS + np.arange(0, 1_500_000_000, 1_000_000)
    write_mixed_rig_bag(tmp_path / 'rig', t, 350.0 + 0.2 * np.sin(np.arange(t.size) / 50),
                        np.full(t.size, 96.25))
    params = tmp_path / 'rig.yaml'
    params.write_text('/sim_node:\n  ros__parameters:\n    inputs.speed_source: joint_state\n'
                      '    inputs.torque_source: wrench\n')
    assert main(['twin', str(tmp_path / 'rig'), '--params-file', str(params), '-r',
                 'speed_measured:=/drive/joint_states', '-r', 'torque_measured:=/flange/wrench',
                 '--out', str(tmp_path)]) == 0
    twin = next(tmp_path.glob('twin_*'))
    capsys.readouterr()
    assert main(['condition', str(twin), '--json']) == 0
    section = json.loads(capsys.readouterr().out)[0]
    assert section['pinion']['revolutions'] >= 4 and section['gear']['revolutions'] >= 4
    assert section['t_s'][1] - section['t_s'][0] > 0.5


def test_a_rig_only_bag_says_what_it_did_not_analyse_and_how(runs, capsys) -> None:
    _, _, bag = runs[0.30]
    assert main(['analyze', bag, '--json']) == 0
    notes = json.loads(capsys.readouterr().out)['not_analysed']
    assert any(n.startswith("/rig/daq: a rig's accelerometer") and
               '--signal accel:/rig/daq.housing --angle tach:/rig/tach:N' in n for n in notes)
    assert any(n.startswith('/rig/tach: a tachometer') for n in notes)
    assert any('no joint_states of the twin' in n for n in notes)
    # condition without the rig's angle names the cause and the line that works.
    err = _fails(['condition', bag], capsys)
    assert 'no joint_states of the twin' in err
    assert f'condition {bag} --signal accel:/rig/daq.housing --angle tach:/rig/tach:N' in err
    # analyze with the rig's signal and angle carries their condition section.
    assert main(['analyze', bag, '--json', '--signal', SIGNAL, '--angle', ANGLE]) == 0
    section = json.loads(capsys.readouterr().out)['condition']
    assert section['angle']['topic'] == '/rig/tach' and section['pinion']['ser'] > 0.02


def test_accelerometers_in_the_nodes_layout_stand_without_the_dte(tmp_path, capsys) -> None:
    """joint_states of both shafts and accel_samples, but no dte_samples: the accelerometer's
    analysis and condition stand on the angle and the channel alone."""
    from rig_bags import _batches, _rosbags
    run = rig_run(0.30, seconds=2.5, sample_rate=20000.0, ramp_s=0.2)
    Writer, store, T, plugin, _, header = _rosbags('mcap')
    z = run.phys.geometry.teeth
    messages = _batches(store, header, run.t_ns, run.accel, 'pinion_radial', 200, 'accel')
    for i in range(0, run.t_ns.size, 200):               # joint_states at 100 Hz
        phi, w = run.phase[i], run.speed[i]
        messages.append((int(run.t_ns[i]), 'joints', store.serialize_cdr(
            T['sensor_msgs/msg/JointState'](
                header=header(run.t_ns[i]), name=['pinion', 'gear'],
                position=np.array([phi / z['pinion'], phi / z['gear']]),
                velocity=np.array([w, w * z['pinion'] / z['gear']]),
                effort=np.array([run.torque, 0.0])), 'sensor_msgs/msg/JointState')))
    messages.sort(key=lambda m: m[0])
    bag = tmp_path / 'layout'
    with Writer(bag, version=9, storage_plugin=plugin) as w:
        conns = {'accel': w.add_connection('/accel_samples', 'sensor_msgs/msg/PointCloud2',
                                           typestore=store),
                 'joints': w.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                            typestore=store)}
        for log, kind, data in messages:
            w.write(conns[kind], log, data)
    assert main(['analyze', str(bag), '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert 'pinion_radial' in result['accelerometers']
    assert result['accelerometers']['pinion_radial']['rms'] > 0
    assert main(['condition', str(bag), '--channel', 'pinion_radial', '--json']) == 0
    section = json.loads(capsys.readouterr().out)[0]
    assert section['signal'] == 'pinion_radial'
    assert section['pinion']['revolutions'] >= 4 and section['pinion']['ser'] > 0.02


def test_a_housing_channel_names_the_tooth_it_points_at_and_the_tooth_at_the_mesh(
        tmp_path, capsys) -> None:
    """The twin knows the path: beside an accelerometer channel's own peak tooth, the tooth
    its DTE points at (at the mesh)."""
    from rig_runs import crack

    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.offline.runup import run_up, RunupProfile
    path = run_up(PhysicalParams(faults=crack(0.3)),
                  RunupProfile(340.0, 350.0, 100.0, dwell=1.2), str(tmp_path))
    assert main(['condition', path, '--json']) == 0
    dte = json.loads(capsys.readouterr().out)[0]
    assert dte['pinion']['tsa_peak_tooth'] in (6, 7, 8)
    assert main(['condition', path, '--channel', 'pinion_radial']) == 0
    text = capsys.readouterr().out
    assert f"(the DTE's, at the mesh: {dte['pinion']['tsa_peak_tooth']})" in text


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 399), max_size=8, unique=True))
@example([]).via('one block')
@example([1, 2, 3, 16, 17, 18]).via('blocks inside the seed')
def test_a_pulse_stream_cleans_as_the_whole_train_does(cuts: list[int]) -> None:
    from gear_dynamics.dsp.angle import PulseCleaner
    t = _pulse_train()
    damaged = np.sort(np.append(np.delete(t, [60, 250]), [t[100] + 30_000, t[300] + 900_000]))
    whole = clean_pulses(damaged, 10)
    cleaner = PulseCleaner(10)
    edges = [0, *sorted(c for c in cuts if c < damaged.size), damaged.size]
    parts = [cleaner.feed(damaged[a:b]) for a, b in zip(edges[:-1], edges[1:])]
    parts.append(cleaner.flush())
    assert np.array_equal(np.concatenate([p[0] for p in parts]), whole.t_ns)
    assert np.array_equal(np.concatenate([p[1] for p in parts]), whole.number)
    assert (cleaner.bridged, cleaner.dropped) == (whole.bridged, whole.dropped) == (2, 2)


def test_records_fed_as_messages_arrive_are_the_bags_records(runs) -> None:
    """The live monitor fed message by message in arrival order (the pulses 150 us after their
    stamp, a batch 100 us after its last sample) gives the records of the bag read at once."""
    from gear_dynamics.bag.rig_messages import message_samples, pulse_times
    from gear_dynamics.offline.rig_condition import rig_condition_records
    from gear_dynamics.realtime.rig_condition import RigConditionMonitor
    run, _, bag = runs[0.30]
    rec = read(bag)
    offline, status = rig_condition_records(rec, SIGNAL, ANGLE, run.phys)
    monitor = RigConditionMonitor(run.phys, 'pinion', PER_REV)
    live = []
    for topic, log, _, msg in sorted(rec.stream_topics(['/rig/daq', '/rig/tach']),
                                     key=lambda m: m[1]):
        if topic == '/rig/tach':
            monitor.add_pulses(pulse_times(msg))
        else:
            monitor.add_samples(*message_samples(msg, 'housing', log))
        live += monitor.step()
    live += monitor.finish()
    assert len(offline) == len(live) >= 4 and status['records'] == len(offline)
    for a, b in zip(offline, live):
        assert (a.start_ns, a.response_period) == (b.start_ns, b.response_period)
        for shaft in ('pinion', 'gear'):
            x, y = a.shafts[shaft].to_dict(), b.shafts[shaft].to_dict()
            assert x['tsa_peak_tooth'] == y['tsa_peak_tooth']
            assert x['revolutions'] == y['revolutions']
            for key in ('rms', 'fm4', 'na4', 'ser', 'm6a', 'kurtosis'):
                assert y[key] == pytest.approx(x[key], rel=1e-9), (shaft, key)
    # Memory stays a record's: the pulses held are about a record's and the fit's.
    assert monitor._knots_t.size < 2 * 560 + 4 * monitor.fit


def test_an_alarm_rises_at_its_levels_and_clears_only_below_its_hysteresis() -> None:
    from gear_dynamics.dsp.condition import indicators
    from gear_dynamics.realtime.rig_condition import ConditionAlarm, RigRecord
    base = indicators(np.cos(36 * 2 * np.pi * np.arange(576) / 576), 36)

    def record(fm4: float) -> RigRecord:
        import dataclasses
        return RigRecord(0, 1, 1, 350.0, {'pinion': dataclasses.replace(base, fm4=fm4)})

    alarm = ConditionAlarm({'fm4': (5.0, 7.0)}, hysteresis=0.1)
    seen = [max((a[0] for a in alarm.update(record(v))), default=0)
            for v in (3.0, 5.2, 4.6, 4.4, 7.5, 6.5, 6.2, 4.4, 9.0, 3.0)]
    assert seen == [0, 1, 1, 0, 2, 2, 1, 0, 2, 0]
    alarm = ConditionAlarm({'fm4': (0.0, 7.0)})               # no WARN level
    assert [max((a[0] for a in alarm.update(record(v))), default=0)
            for v in (8.0, 6.0, 5.0)] == [2, 0, 0]


def test_the_monitor_holds_a_bounded_angle_without_samples_and_samples_without_an_angle() -> None:
    """A node beside a rig for days: pulses with no accelerometer, or an accelerometer whose
    tachometer stopped, hold bounded memory, and what was left out is counted."""
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime.rig_condition import RigConditionMonitor
    monitor = RigConditionMonitor(PhysicalParams(), 'pinion', 10, held_s=2.0)
    pulses = _pulse_train(20_000)
    for i in range(0, pulses.size, 500):
        monitor.add_pulses(pulses[i:i + 500])
        monitor.step()
    assert monitor._knots_t.size < 8 * monitor.fit
    t0 = int(pulses[-1]) + 10**9                         # samples after the last pulse
    for k in range(10):
        t = t0 + k * 10**9 + np.arange(20_000) * 50_000
        monitor.add_samples(t, np.zeros(t.size))
        monitor.step()
    assert monitor._pending_n <= 3 * 20_000
    assert monitor.counts.without_angle >= 7 * 20_000


def test_compare_sets_the_rigs_indicators_beside_its_twins(tmp_path, capsys) -> None:
    """The twin driven by the rig bag's measured speed and torque, then its channel's
    indicators beside the rig's own accelerometer on the rig's own tachometer."""
    run = rig_run(0.30, seconds=3.0, sample_rate=20000.0, ramp_s=0.3, drift=0.0)
    every = slice(None, None, 20)                             # speed and torque at 1 kHz
    t = (run.t_ns - run.t_ns[0]) * 1e-9
    bag = tmp_path / 'rig'
    write_condition_bag(bag, run.t_ns, run.accel, jittered(run.pulses_ns),
                        encoder=(run.t_ns[every], run.angle[every],
                                 np.gradient(run.angle, t)[every]),
                        torque=(run.t_ns[every], np.full(run.t_ns[every].size, run.torque)))
    params = tmp_path / 'rig.yaml'
    params.write_text('/sim_node:\n  ros__parameters:\n    inputs.speed_source: joint_state\n'
                      '    inputs.torque_source: wrench\n')
    assert main(['twin', str(bag), '--params-file', str(params), '-r',
                 'speed_measured:=/drive/joint_states', '-r', 'torque_measured:=/flange/wrench',
                 '--out', str(tmp_path)]) == 0
    twin = str(next(tmp_path.glob('twin_*')))
    capsys.readouterr()
    assert main(['compare', str(bag), twin, '--signal', 'accel:pinion_radial:/rig/daq.housing',
                 '--angle', ANGLE, '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['twin_signal'] == 'its channel pinion_radial'
    assert out['rig']['pinion']['revolutions'] > 50 and out['twin']['pinion']['revolutions'] > 4
    # The rig is cracked, its twin (the default gear set) is not: the rig's SER stands out.
    assert out['rig']['pinion']['ser'] > 3 * out['twin']['pinion']['ser']
    assert main(['compare', str(bag), twin, '--signal', 'accel:/rig/daq.housing',
                 '--angle', ANGLE]) == 0
    text = capsys.readouterr().out
    assert '(no channel named: accel:NAME:TOPIC)' in text and '(rig / twin)' in text


def test_the_twin_names_the_tooth_at_the_mesh_behind_a_housings_path(runs, tmp_path,
                                                                    capsys) -> None:
    """A parameter file that models the rig's channel (accelerometers.housing): the twin runs
    a crack through that path, and the rig's peak tooth less the path's shift is the tooth the
    DTE points at (the rig's own DTE, on the same zero: the first pulse)."""
    from rig_runs import housing

    from gear_dynamics.dsp.condition import ShaftAverages
    run, _, bag = runs[0.30]
    h = housing(40000.0)
    mode = h.modes[0]
    params = tmp_path / 'rig.yaml'
    params.write_text(
        '/sim_node:\n  ros__parameters:\n    accelerometers:\n      names: [housing]\n'
        '      housing:\n        bearing: pinion\n        direction: [0.0, 0.0, 1.0]\n'
        f'        modes:\n          frequency: [{mode.frequency}]\n'
        f'          damping: [{mode.damping}]\n          gain: [{mode.gain}]\n'
        f'        noise: {h.noise}\n        bandwidth: {h.bandwidth}\n')
    section = _condition(bag, '--params-file', str(params), capsys=capsys)
    assert 'mesh_tooth' not in section['pinion']        # no NAME: no path to the twin's channel
    code = main(['condition', bag, '--signal', 'accel:housing:/rig/daq.housing', '--angle',
                 ANGLE, '--params-file', str(params), '--json'])
    out = capsys.readouterr()
    assert code == 0, out.err
    rig = json.loads(out.out)[0]['pinion']
    z1 = run.phys.geometry.z1
    keep = (run.t_ns > run.t_ns[0] + 6e9) & (run.t_ns < run.pulses_ns[-50])
    zero = TWO_PI * run.pulse_number[0] / PER_REV
    dte = ShaftAverages(run.phys.geometry.teeth)
    dte.feed(run.phase[keep] - z1 * zero, run.dte[keep])
    at_mesh = dte.indicators(run.phys.faults.contact_ratio)['pinion'].tsa_peak_tooth
    assert rig['path_shift_teeth'] != 0
    assert (rig['mesh_tooth'] - at_mesh + 1) % z1 <= 2          # within a tooth
