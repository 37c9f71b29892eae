"""Encoders and a tachometer: the shaft angles with their vibration, the pulses they give.

The two encoders' TE is the model's ``rotation_te``; the vibratory rotation splits between the
shafts as the 8-DOF torsional equations say (the common rotation free); a tachometer pulse
is where its shaft passes 2 pi k / N, at a time a four times finer grid agrees with.
"""

import math

from batch_cuts import cut
from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gear_dynamics import bag
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.measurement import measurement
from gear_dynamics.offline.runup import run_up, RunupProfile
from gear_dynamics.offline.twin import recorded_events
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.sensors import shaft_angles, Tachometer, TachometerSpec

PHYS = PhysicalParams()


def _run(speed=330.0, torque=96.25, seconds=0.1, config=None):
    config = config or RealtimeConfig()
    v = VirtualGearPair(PHYS, speed, torque=torque, config=config)
    return v.advance_to_index(int(seconds * config.sample_rate), catch_up=False)


def test_the_encoders_te_is_the_rotation_te_and_the_common_rotation_is_free():
    b = _run()
    theta1, theta2 = shaft_angles(PHYS, b.mesh_phase, b.rotation_te)
    te = PHYS.rm1 * theta1 - PHYS.rm2 * theta2
    # To the rounding of the rigid angles (rm1 theta_1 is metres after a few hundred turns).
    rounding = 8 * np.finfo(float).eps * PHYS.rm1 * np.abs(theta1).max()
    np.testing.assert_allclose(te, b.rotation_te, rtol=0, atol=rounding)
    assert rounding < 1e-9 * np.ptp(b.rotation_te) * 1e4
    # The vibratory parts: no net angular momentum about the rigid mode (8-DOF: I1 th1''/rm1
    # + I2 th2''/rm2 = 0 with T2 = T1 rm2/rm1) and both rotate (not one shaft alone).
    z1, z2 = PHYS.geometry.z1, PHYS.geometry.z2
    d1, d2 = theta1 - b.mesh_phase / z1, theta2 - b.mesh_phase / z2
    assert np.abs(PHYS.I1x * d1 / PHYS.rm1 + PHYS.I2y * d2 / PHYS.rm2).max() < 1e-15
    assert np.ptp(d1) > 0 and np.ptp(d2) > 0 and np.ptp(d1) < 1e-3


def test_a_run_up_records_encoders_and_tachometer_that_the_measurement_reads(tmp_path):
    """encoder_samples at every sample; its TE (``--signal encoders:encoder_samples``) is the
    replayed rotation_te up to the encoders' zero; the tachometer's pulses count the pinion's
    revolutions, k / N of a revolution each."""
    path = run_up(PHYS, RunupProfile(300.0, 400.0, 400.0, dwell=0.05), str(tmp_path),
                  tachometer=TachometerSpec('pinion', 10))
    rec = bag.read(path)
    meas = measurement(rec, 'encoders:encoder_samples')
    assert meas.quantity == 'rotation_te'
    twin = rec.twin()
    again = twin.replay(recorded_events(rec), twin.grid.nearest(int(meas.t_ns[-1])))
    assert np.array_equal(again.t_ns, meas.t_ns)
    want = again.rotation_te - again.rotation_te.mean()
    got = meas.values - meas.values.mean()
    assert np.abs(got - want).max() < 1e-9 * np.ptp(want)
    pulses = np.concatenate([b['t_ns'] for b in rec.point_samples('tachometer')])
    numbers = np.concatenate([b['pulse'] for b in rec.point_samples('tachometer')])
    assert np.all(np.diff(numbers) == 1) and np.all(np.diff(pulses) > 0)
    revolutions = (again.mesh_phase[-1] - again.mesh_phase[0]) / PHYS.geometry.z1 / (2 * np.pi)
    assert abs(pulses.size - 10 * revolutions) <= 1
    # Each pulse where the pinion's angle, with its deflection and vibration, is k / N of a
    # turn (to the nanosecond of its stamp: 400 rad/s x 1 ns); its rigid angle differs by
    # the static deflection's rotation (0.6 mrad here), which shows it is the angle with it.
    at, grid = (pulses - again.t_ns[0]).astype(float), (again.t_ns - again.t_ns[0]).astype(float)
    angle = np.interp(at, grid, shaft_angles(PHYS, again.mesh_phase, again.rotation_te)[0])
    assert np.abs(angle - numbers * 2 * np.pi / 10).max() < 1e-6
    rigid = np.interp(at, grid, again.mesh_phase) / PHYS.geometry.z1
    assert np.abs(rigid - numbers * 2 * np.pi / 10).min() > 1e-4


def test_the_pulse_times_agree_with_a_four_times_finer_grid():
    """Linear interpolation on the full-rate grid at 20 kHz: within 50 ns of 80 kHz's (measured:
    16 ns at most, the vibration's curvature within a sample; a rig's tachometer sampled at
    66.7 kHz resolves 15 us)."""
    spec = TachometerSpec('gear', 37)
    times = []
    for rate, sub in ((20_000.0, 16), (80_000.0, 4)):
        b = _run(seconds=0.05, config=RealtimeConfig(sample_rate=rate, substeps=sub))
        times.append(Tachometer(spec, PHYS).pulses(b))
    (t20, k20), (t80, k80) = times
    common = np.intersect1d(k20, k80)
    assert common.size > 50
    a = t20[np.searchsorted(k20, common)]
    c = t80[np.searchsorted(k80, common)]
    assert np.abs(a - c).max() <= 50


@settings(max_examples=30, deadline=None)
@given(cuts=st.lists(st.integers(1, 300), min_size=1, max_size=10))
@example(cuts=[1])
@example(cuts=[3, 1, 1, 1, 250])
def test_the_pulses_do_not_depend_on_how_the_samples_are_cut(cuts):
    b = _run(seconds=0.06)
    whole = Tachometer(TachometerSpec('pinion', 60), PHYS).pulses(b)
    tach = Tachometer(TachometerSpec('pinion', 60), PHYS)
    parts = [tach.pulses(piece) for piece in cut(b, cuts)]
    assert np.array_equal(np.concatenate([p[0] for p in parts]), whole[0])
    assert np.array_equal(np.concatenate([p[1] for p in parts]), whole[1])


def test_a_shaft_turning_back_gives_its_pulses_in_time_order():
    tach = Tachometer(TachometerSpec('pinion', 4), PHYS)
    angle = np.array([0.1, 2.0, 3.5, 1.0, -0.2])        # forward past pi/2, pi, back again
    t, k = tach.pulses_at(np.arange(5), np.arange(5) * 1000, angle)
    assert list(k) == [1, 2, 2, 1, 0]
    assert np.all(np.diff(t) >= 0)
    assert t[0] == round((math.pi / 2 - 0.1) / 1.9 * 1000)


def test_a_bad_tachometer_is_refused_by_name():
    with pytest.raises(ParameterError, match='tachometer.shaft'):
        TachometerSpec('spindle')
    with pytest.raises(ParameterError, match='tachometer.pulses_per_rev'):
        TachometerSpec('gear', 0)


def test_analyze_reads_the_speed_off_the_tachometer(tmp_path):
    """Speed from the pulse intervals: the run-up's 300 and 400 rad/s (within the vibration),
    no pulse missing."""
    from gear_dynamics.offline.analysis import analyze
    path = run_up(PHYS, RunupProfile(300.0, 400.0, 400.0, dwell=0.1), str(tmp_path),
                  tachometer=TachometerSpec('gear', 25))
    tach = analyze(bag.read(path, {'events'}))['tachometer']
    ratio = PHYS.geometry.z1 / PHYS.geometry.z2                  # the gear turns slower
    assert tach['shaft'] == 'gear' and tach['pulses_per_rev'] == 25 and tach['missing'] == 0
    assert tach['speed_rad_s']['min'] == pytest.approx(300.0 * ratio, rel=0.01)
    assert tach['speed_rad_s']['max'] == pytest.approx(400.0 * ratio, rel=0.01)


def test_a_runaway_angle_gives_no_pulses_instead_of_a_huge_allocation():
    """Found by the node's input storm: a shaft angle of 7e110 rad inside one batch (a state
    running away) made the pulse buffer 'exceed the maximum dimension' and stopped the tick."""
    tach = Tachometer(TachometerSpec('pinion', 10), PHYS)
    angle = np.array([3558.08, 3558.10, 7.186e110, 7.186e110])
    t, k = tach.pulses_at(np.arange(4), np.arange(4) * 50_000, angle)
    assert t.size == 0 and k.size == 0
    t, k = tach.pulses_at(np.arange(4, 6), np.arange(4, 6) * 50_000, np.array([np.nan, 1.0]))
    assert t.size == 0
    # A sane batch after the model's restart (a gap on the grid) counts again.
    t, k = tach.pulses_at(np.arange(9, 12), np.arange(9, 12) * 50_000, np.array([0.1, 0.5, 0.9]))
    assert list(k) == [1]


def test_a_shaft_angle_beyond_exact_counts_gives_no_pulses_and_no_crash():
    """Above 2^52 pulses a count k + 1 == k: the compiled loop never reached its level and
    wrote past its buffer (a segfault in the input storm). Small steps at 1e15 rad."""
    tach = Tachometer(TachometerSpec('pinion', 60), PHYS)
    angle = 1e15 + np.arange(20) * 0.5
    t, k = tach.pulses_at(np.arange(20), np.arange(20) * 50_000, angle)
    assert t.size == k.size == 0
    t, k = tach.pulses_at(np.arange(100, 120), np.arange(100, 120) * 50_000,
                          np.arange(20) * 0.5)   # a later stretch (not joined to the first)
    assert t.size > 0                       # an ordinary angle after it still counts
