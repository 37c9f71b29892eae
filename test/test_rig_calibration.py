"""Calibration from a rig's own bag: its measured inputs drive the twin, its encoders are fitted.

Ground truth made as a rig would make it: a drive speed (run-up 340 -> 430 rad/s) and a flange
torque (drive, then a reversal to coast) measured at 1 kHz with noise, written by rosbags'
Writer (not the project's); the twin with four hidden parameters follows them as sim_node with
the truth's parameter file would (``twin``), and two encoders read its rotations (24-bit,
20 nm of noise at the pinion's radius, an unknown zero) into the same rig bag, MCAP storage.
``calibrate RIG_BAG --params-file --r ... --signal encoders:...`` must then recover every hidden
value within 3 %. The torque reversal is what makes the half backlash identifiable from
encoders: their zero is unknown, and only contact on both flanks fixes the 2 b between them.
"""

import json

import numpy as np
import pytest
from rig_bags import ENCODER_TOPIC, SPEED_TOPIC, TORQUE_TOPIC, write_rig_bag
import yaml

from gear_dynamics import bag
from gear_dynamics.cli import main
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline import calibrate as cal
from gear_dynamics.offline.twin import follow_rig, recorded_events
from gear_dynamics.settings import params_file

BASE = PhysicalParams()
HIDDEN = {'khm1': 1.3, 'ch': 0.6, 'backlash_half': 1.25, 'e_r[0]': 1.2}
FIT = ','.join(f'gear.{k}' for k in HIDDEN)
REMAPS = ['-r', f'speed_measured:={SPEED_TOPIC}', '-r', f'torque_measured:={TORQUE_TOPIC}']
#: Encoder resolution (counts a turn), noise at the pinion's mean radius (m), zero (rad).
COUNTS, ENCODER_NOISE, ZERO = 2 ** 24, 2e-8, 0.3


def parameter_file(path, phys=None):
    """A node parameter file: measured speed and torque; the gear set ``phys`` (or none)."""
    params = {'inputs': {'speed_source': 'joint_state', 'torque_source': 'wrench',
                         'delay': 0.005}}
    if phys is not None:
        params['gear'] = {'khm1': phys.khm1, 'ch': phys.ch,
                          'backlash_half': phys.backlash_half, 'e_r': list(phys.e_r)}
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    return str(path)


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    """(rig bag, the start's parameter file, the hidden gear set, the hidden twin's bag)."""
    d = tmp_path_factory.mktemp('rig')
    hidden = cal.with_values(BASE, list(HIDDEN), [cal.value_of(BASE, k) * f
                                                  for k, f in HIDDEN.items()])
    rng = np.random.default_rng(7)
    n = 1000                                               # 1 s at 1 kHz
    s = np.arange(n) / 1000
    t_ns = 1_700_000_000 * 10**9 + np.arange(n) * 1_000_000
    speed = 340.0 + 90.0 * s + 0.3 * rng.standard_normal(n)
    torque = np.interp(s, [0, 0.5, 0.6, 1], [96.25, 96.25, -96.25, -96.25]) \
        + 1.0 * rng.standard_normal(n)
    write_rig_bag(d / 'inputs', t_ns, speed, torque)
    truth = params_file.load(parameter_file(d / 'truth.yaml', hidden))
    remaps = {'speed_measured': SPEED_TOPIC, 'torque_measured': TORQUE_TOPIC}
    twin_path = follow_rig(bag.read(str(d / 'inputs')), truth, str(d / 'twin'), remaps=remaps)
    twin = bag.read(twin_path)
    v = twin.twin()
    last = v.grid.nearest(int(twin.samples()['t_ns'][-1]))
    out = v.replay(recorded_events(twin), last)
    g = hidden.geometry
    theta = np.column_stack([out.mesh_phase / g.z1 + out.rotation_te / hidden.rm1 + ZERO,
                             out.mesh_phase / g.z2])[::2]             # 10 kHz
    theta += ENCODER_NOISE / hidden.rm1 * rng.standard_normal(theta.shape)
    q = 2 * np.pi / COUNTS
    angles = np.round(np.mod(theta, 2 * np.pi) / q) * q
    write_rig_bag(d / 'rig', t_ns, speed, torque, encoders=(out.t_ns[::2], angles),
                  storage='mcap')
    return str(d / 'rig'), parameter_file(d / 'start.yaml'), hidden, twin_path


@pytest.mark.slow
def test_calibration_from_a_rig_bag_recovers_every_hidden_value(rig, tmp_path, capsys):
    path, start, hidden, _ = rig
    out = tmp_path / 'fitted.yaml'
    assert main(['calibrate', path, '--params-file', start, *REMAPS, '--signal',
                 f'encoders:{ENCODER_TOPIC}', '--fit', FIT, '--out', str(out), '--json',
                 '--workers', '2', '--population', '4', '--generations', '8']) == 0
    result = json.loads(capsys.readouterr().out)
    for p in result['parameters']:
        truth = cal.value_of(hidden, p['key'].removeprefix('gear.'))
        assert p['identified'] and abs(p['value'] / truth - 1) < 0.03, p
        # The standard errors are honest: the error is a few of them at most.
        assert abs(p['value'] - truth) < 4 * p['std_error'] + 1e-3 * truth, p
    # The residual is the encoders' noise and quantisation: both encoders', the gear's seen
    # through Z2 / Z1 at the pinion's radius.
    quantisation = 2 * np.pi / COUNTS * hidden.rm1 / np.sqrt(12)
    g = hidden.geometry
    both = np.hypot(ENCODER_NOISE, quantisation) * np.hypot(1.0, g.z2 / g.z1)
    assert result['rms_residual_m'] == pytest.approx(both, rel=0.1)
    fitted = params_file.gear_set(params_file.load(str(out)))
    for key in HIDDEN:
        assert cal.value_of(fitted, key) == pytest.approx(cal.value_of(hidden, key), rel=0.03)
    # The fitted twin on the same run (the rig's file, then the fitted one: later files win)
    # reads on its encoders what the rig's read.
    assert main(['twin', path, '--params-file', start, '--params-file', str(out), *REMAPS,
                 '--out', str(tmp_path / 'twins')]) == 0
    capsys.readouterr()
    (made,) = (tmp_path / 'twins').iterdir()
    assert bag.read(str(made)).gear_set().khm1 == fitted.khm1
    assert main(['compare', path, str(made), '--signal', f'encoders:{ENCODER_TOPIC}',
                 '--bins', '10', '--json']) == 0
    orders = json.loads(capsys.readouterr().out)['orders']
    assert orders['1']['bins'] >= 8 and orders['1']['rms_db'] < 0.6, orders['1']


def test_a_rig_bag_needs_the_parameter_file_and_its_topics_mapped(rig, tmp_path, capsys):
    path, start, _, _ = rig
    args = ['calibrate', path, '--signal', f'encoders:{ENCODER_TOPIC}', '--fit', FIT,
            '--out', str(tmp_path / 'f.yaml')]
    assert main(args) == 2
    assert "a rig's own bag" in capsys.readouterr().err
    assert main(args + ['--params-file', start]) == 1         # the node's own topic names
    assert 'map it with -r speed_measured:=TOPIC' in capsys.readouterr().err
    assert main(args + ['--params-file', start, *REMAPS[:2], '-r', 'torque_measured']) == 2
    assert 'expected FROM:=TO' in capsys.readouterr().err


def test_compare_puts_the_rigs_encoder_orders_beside_the_twins(rig, tmp_path, capsys):
    """compare RIG_BAG TWIN_BAG --signal encoders:...: the rig's measured TE order cuts beside
    the twin's (replayed: what two encoders on it read). The hidden set's twin matches the rig
    within what 10 kHz encoders resolve (5 samples a mesh period: about 0.3 dB); the unfitted
    start's twin is off by decibels."""
    path, start, _, hidden_twin = rig
    values = params_file.load(start)
    remaps = {'speed_measured': SPEED_TOPIC, 'torque_measured': TORQUE_TOPIC}
    start_twin = follow_rig(bag.read(path), values, str(tmp_path), remaps=remaps)
    results = []
    for twin in (hidden_twin, start_twin):
        assert main(['compare', path, twin, '--signal', f'encoders:{ENCODER_TOPIC}',
                     '--bins', '10', '--json']) == 0
        results.append(json.loads(capsys.readouterr().out))
    same, other = results
    assert same['overlap_rad_s'][0] < 350 and same['overlap_rad_s'][1] > 420
    # Order 2 (4 kHz) is beyond what 10 kHz encoders resolve: said, not compared.
    assert same['orders']['2']['bins'] == 0
    for k in ('1', 'A'):
        assert same['orders'][k]['bins'] >= 8
        assert same['orders'][k]['rms_db'] < 0.6, (k, same['orders'][k])
    assert other['orders']['1']['rms_db'] > max(1.5, 4 * same['orders']['1']['rms_db'])
    assert main(['compare', path, hidden_twin, '--signal', '/rig/te.data']) == 1
    assert 'order cuts need the mesh phase' in capsys.readouterr().err


@pytest.mark.slow
def test_calibration_to_a_rigs_accelerometer_recovers_the_gear_set_and_the_housing(
        tmp_path, capsys):
    """A rig bag (rosbags' Writer, MCAP) of measured speed and torque and an accelerometer on
    the pinion housing (PointCloud2 batches, 2 m/s^2 of noise), made by a twin with a hidden
    gear set and a hidden housing: ``calibrate --signal accel:pinion_radial:/rig/accel``
    from a parameter file with the default housing recovers all four within 3 %."""
    from rig_bags import ACCEL_TOPIC

    from gear_dynamics.sensors import Accelerometer, HousingMode
    hidden = cal.with_values(BASE, ['khm1', 'ch'], [BASE.khm1 * 1.3, BASE.ch * 0.7])
    rng = np.random.default_rng(11)
    n = 1000
    s = np.arange(n) / 1000
    t_ns = 1_700_000_000 * 10**9 + np.arange(n) * 1_000_000
    speed = 280.0 + 140.0 * s + 0.3 * rng.standard_normal(n)
    torque = 96.25 + 1.0 * rng.standard_normal(n)
    write_rig_bag(tmp_path / 'inputs', t_ns, speed, torque)
    truth_file = tmp_path / 'truth.yaml'
    params_file.dump(hidden, str(truth_file), [], Accelerometer(
        'pinion_radial', 'pinion', (0, 0, 1), (HousingMode(4200.0, 0.05, 0.32),), noise=2.0))
    truth = {**params_file.load(str(truth_file)),
             **params_file.load(parameter_file(tmp_path / 'inputs.yaml'))}
    remaps = {'speed_measured': SPEED_TOPIC, 'torque_measured': TORQUE_TOPIC}
    twin = bag.read(follow_rig(bag.read(str(tmp_path / 'inputs')), truth, str(tmp_path / 'tw'),
                               remaps=remaps))
    samples = list(twin.accelerometer_samples())
    a_ns = np.concatenate([b['t_ns'] for b in samples])
    values = np.concatenate([b['pinion_radial'] for b in samples])
    write_rig_bag(tmp_path / 'rig', t_ns, speed, torque, storage='mcap',
                  accel=(a_ns, values, 'pinion_radial'))
    out = tmp_path / 'fitted.yaml'
    assert main(['calibrate', str(tmp_path / 'rig'), '--params-file',
                 parameter_file(tmp_path / 'start.yaml'), *REMAPS, '--signal',
                 f'accel:pinion_radial:{ACCEL_TOPIC}', '--fit',
                 'gear.khm1,gear.ch,housing.frequency[0],housing.gain[0]', '--out', str(out),
                 '--json', '--workers', '2', '--population', '6', '--generations', '10']) == 0
    result = json.loads(capsys.readouterr().out)
    want = {'gear.khm1': hidden.khm1, 'gear.ch': hidden.ch, 'housing.frequency[0]': 4200.0,
            'housing.gain[0]': 0.32}
    for p in result['parameters']:
        assert p['identified'] and abs(p['value'] / want[p['key']] - 1) < 0.03, p
