"""The tracker: its detector's threshold, its window's step, its alarms, on rig bags.

The rig bags are written by rosbags' Writer from a twin whose gear pair changes (a 10 % step
in khm1), with a 2^20-count encoder on each shaft and measured inputs with jitter
(:mod:`track_runs`); the 20-seed figures are ``bench/bench_track.py``'s.
"""

import json
import sys
import threading

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import track_runs as TR

from gear_dynamics import bag
from gear_dynamics.cli import main
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.track import track_bag
from gear_dynamics.settings import params_file
from gear_dynamics.tracking import (
    ChangeDetector,
    cusum_arl,
    cusum_threshold,
    EncoderTE,
    track_update,
    TrackSettings,
    window_fit,
)
from gear_dynamics.tracking.settings import EncoderSpec

pytestmark = pytest.mark.xdist_group('tracking')

STEP_AT, SECONDS = 6.3, 12.0


def test_the_cusum_threshold_gives_the_run_length_a_simulation_measures():
    """Siegmund's run length (what the threshold is derived from) against 4000 simulated
    in-control CUSUMs of N(0, 1) steps at thresholds whose run lengths can be simulated."""
    rng = np.random.default_rng(5)
    k = 0.5
    for h in (2.0, 3.0, 4.0):
        runs = np.zeros(4000)
        s = np.zeros(4000)
        alive = np.ones(4000, bool)
        n = 0
        while alive.any():
            n += 1
            s[alive] = np.maximum(0.0, s[alive] + rng.standard_normal(alive.sum()) - k)
            hit = alive & (s >= h)
            runs[hit] = n
            alive &= ~hit
        assert runs.mean() == pytest.approx(cusum_arl(h, k), rel=0.08), h
    # The default's: one false detection in 30 days, 0.5 s windows, one parameter, two sides.
    h = TrackSettings().threshold
    assert cusum_arl(h, k) == pytest.approx(2 * 30 * 86400 / 0.5, rel=1e-6)
    assert cusum_threshold(cusum_arl(3.0, k), k) == pytest.approx(3.0)


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ParameterError, match='track.parameters'):
        TrackSettings(('gear.nope',))
    with pytest.raises(ParameterError, match='track.parameters'):
        TrackSettings(('housing.gain[0]',))
    with pytest.raises(ParameterError, match='track.window'):
        TrackSettings(window=0.0)
    with pytest.raises(ParameterError, match='track.alarm.error'):
        TrackSettings(warn=0.1, error=0.05)
    with pytest.raises(ParameterError, match='track.signal'):
        EncoderSpec.parse('/rig/encoders')
    assert EncoderSpec.parse('encoders:/rig/enc:a,b') == EncoderSpec('/rig/enc', ('a', 'b'))
    values = {'track.parameters': ['gear.khm1', 'gear.ch'], 'track.window': 1.0}
    assert TrackSettings.from_values(values).keys == ('khm1', 'ch')


def test_a_window_step_recovers_a_linear_model_with_honest_standard_errors():
    """400 windows of a linear model with white noise: the estimates' errors over their own
    standard errors are N(0, 1); a parameter that moves nothing is held, not estimated."""
    rng = np.random.default_rng(2)
    m = 400
    t = np.linspace(0, 1, m)
    slopes = np.stack([np.sin(40 * t), np.cos(25 * t) + 0.3 * np.sin(40 * t), 0 * t])
    truth = np.array([0.02, -0.01, 0.0])
    z = []
    for _ in range(400):
        r = slopes.T @ truth + 0.05 * rng.standard_normal(m)
        fit = window_fit(np.zeros(3), r, slopes, max_se=0.05)
        assert list(fit.determined) == [True, True, False]
        z.append((fit.estimate[:2] - truth[:2]) / fit.se[:2])
        assert fit.estimate[2] == 0.0 and np.isinf(fit.se[2])
    z = np.array(z)
    assert np.std(z, axis=0) == pytest.approx([1.0, 1.0], abs=0.12)
    assert abs(fit.correlation) < 0.2                      # white: what is left is noise


def test_a_chaotic_window_is_held():
    """Slopes carried through a rattle grow without bound: nothing is estimated from them."""
    slopes = np.array([np.linspace(0, 1e5, 100)])
    fit = window_fit(np.zeros(1), np.ones(100), slopes, max_se=0.05)
    assert fit.chaotic and not fit.determined.any()


def test_the_tracked_estimate_holds_what_a_window_does_not_determine():
    """Correlated a priori, a held parameter still does not move with the other's update."""
    x = np.zeros(2)
    cov = np.array([[1e-4, 0.8e-4], [0.8e-4, 1e-4]])
    fit = window_fit(np.zeros(2), np.full(50, 0.1), np.stack([np.ones(50), np.zeros(50)]),
                     max_se=0.5)
    assert list(fit.determined) == [True, False]
    x2, cov2 = track_update(x, cov, fit, 1e-6)
    assert x2[1] == 0.0 and x2[0] > 0.0
    assert cov2[1, 1] >= cov[1, 1]                # its uncertainty grows, never shrinks


def test_the_detector_finds_a_shift_names_its_start_and_clears_with_hysteresis():
    d = ChangeDetector(('gear.khm1',), k=0.5, h=5.0, warn=0.05, error=0.10, hysteresis=0.2)
    det = np.array([True])
    for i in range(10):                                   # in control
        assert not d.step(i, np.array([0.3 * (-1) ** i]), det).any()
    assert d.alarms(np.array([0.0]), np.array([0.01])) == []
    new = [d.step(10 + i, np.array([-4.0]), det)[0] for i in range(3)]
    assert new == [False, True, False]                   # -3.5 then -7: found at the second
    assert d.since_ns[0] == 10
    alarms = d.alarms(np.array([-0.104]), np.array([0.012]))
    assert alarms[0].level == 2 and alarms[0].text() == 'gear.khm1 -10.4 % +- 1.2 % since 0.0 s'
    assert d.alarms(np.array([-0.09]), np.array([0.01]))[0].level == 2      # hysteresis
    assert d.alarms(np.array([-0.07]), np.array([0.01]))[0].level == 1
    assert d.alarms(np.array([-0.01]), np.array([0.01])) == []
    for i in range(20):                                   # the change goes away
        d.step(20 + i, np.array([0.0]), det)
    assert not d.found[0]


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=8))
@example(cuts=[1])
@example(cuts=[3, 1, 1, 1, 250])
def test_the_encoder_te_does_not_depend_on_how_the_samples_are_cut(cuts):
    """Message by message or all at once: the same bits (whole turns added, not summed), and
    the TE of the unwrapped angles."""
    phys = PhysicalParams()
    rng = np.random.default_rng(1)
    n = 1000
    t = np.arange(n) * 1e-4
    theta1 = 350 * t + 1e-5 * rng.standard_normal(n)
    theta2 = theta1 * phys.geometry.z1 / phys.geometry.z2
    angles = np.mod(np.column_stack([theta1, theta2]) + 0.3, 2 * np.pi)
    whole = EncoderTE(phys).convert(angles)
    conv, parts, i = EncoderTE(phys), [], 0
    for c in cuts:
        parts.append(conv.convert(angles[i:i + c]))
        i += c
    parts.append(conv.convert(angles[i:]))
    assert np.array_equal(np.concatenate(parts), whole)
    u = np.unwrap(angles, axis=0)
    expect = phys.rm1 * (u[:, 0] - u[:, 1] * phys.geometry.z2 / phys.geometry.z1)
    assert np.allclose(whole, expect, rtol=0, atol=1e-12)


@pytest.fixture(scope='module')
def step_run(tmp_path_factory):
    """A 12 s rig bag: khm1 10 % down at 6.3 s, steady drive at 350 rad/s."""
    d = tmp_path_factory.mktemp('track_step')
    return TR.rig_track_run(d, SECONDS, seed=4, schedule=TR.step_schedule('khm1', STEP_AT, 0.9))


@pytest.fixture(scope='module')
def step_result(step_run):
    settings_ = TrackSettings(('gear.khm1', 'gear.ch'))
    return track_bag(bag.read(step_run.bag), params_file.load(step_run.params), settings_,
                     TR.SIGNAL, TR.REMAPS)


def _t(result, r):
    return (r.end_ns - result.t0_ns) * 1e-9


def test_a_stiffness_step_is_detected_within_two_seconds_and_tracked(step_result):
    res = step_result
    before = [r for r in res.records if _t(res, r) < STEP_AT]
    assert before and all(not r.alarms for r in before)
    assert all(r.determined.all() and not r.note for r in before)
    changes = res.alarm_changes()
    assert changes, 'no alarm'
    t_alarm, line = changes[0]
    assert 'gear.khm1 -' in line and t_alarm - STEP_AT <= 2.0
    assert not any('gear.ch' in line for _, line in changes)
    after = [r for r in res.records if _t(res, r) >= STEP_AT + 5.0][0]
    # Within 2 standard errors of the truth 5 s after the step.
    assert abs(after.value[0] - 0.9 * PhysicalParams().khm1) <= 2 * after.se[0]
    assert after.level >= 1
    since = after.alarms[0].since_ns - res.t0_ns
    assert STEP_AT - 1.0 <= since * 1e-9 <= STEP_AT + 0.5


def _fields(res):
    return [repr((r.start_ns, r.end_ns, r.value, r.se, r.window_value, r.z, r.found,
                  r.residual, r.note, [a.text(0) for a in r.alarms])) for r in res.records]


def _step_track(step_run):
    return track_bag(bag.read(step_run.bag), params_file.load(step_run.params),
                     TrackSettings(('gear.khm1', 'gear.ch')), TR.SIGNAL, TR.REMAPS)


def test_the_follower_resumes_from_the_windows_runs_with_the_same_records(step_run,
                                                                           monkeypatch):
    """A window's first run passes the next window's start on the follower's set: the follower
    takes its state there instead of running (once a window, its cost). Tracking with that
    off (no mark in the scripts: the follower runs every stretch) gives the same records, to
    the bit; with it on the follower runs only where a window's set was not its own. (Each
    window's run from the follower's state: :attr:`Tracker.carry` off.)"""
    from gear_dynamics.realtime import VirtualGearPair
    from gear_dynamics.realtime.events import ReplayScript
    from gear_dynamics.tracking.tracker import Tracker
    monkeypatch.setattr(Tracker, 'carry', False)
    calls = []
    real = VirtualGearPair.replay_to
    def counted(self, *a, **k):
        if sys._getframe(1).f_code.co_name == '_follow_to':   # the tracker's follower's
            calls.append(1)
        return real(self, *a, **k)
    monkeypatch.setattr(VirtualGearPair, 'replay_to', counted)
    again = _step_track(step_run)
    windows = len(again.records)
    # The first stretch, and those after a window whose set the follower then left (a change
    # found: the follower goes on with the estimate).
    changed = sum(1 for a, b in zip(again.records, again.records[1:])
                  if not np.array_equal(a.found, b.found) or a.found.any())
    assert len(calls) <= 1 + changed < windows
    calls.clear()
    monkeypatch.setattr(ReplayScript, 'marked', lambda self, sample: self)
    alone = _step_track(step_run)
    assert len(alone.records) == windows > 10 and len(calls) == windows  # every stretch
    assert _fields(alone) == _fields(again)


def test_a_window_goes_on_from_the_last_ones_run_with_the_estimates_of_a_fresh_start(
        step_run, step_result, monkeypatch):
    """Tracker.carry: where windows touch on the follower's set, a window's first run goes on
    from the last one's at its start, state and sensitivities, instead of simulating the skip
    again from the follower's state with the equilibrium's sensitivities. Through the 10 %
    step (a change found, converging, the follower on the new set) the records are those of
    the fresh starts: every estimate within 1e-6 of its standard error (the skip's transient
    is gone in both), the same windows held, the same alarms; the windows that go on (all
    while no change is found) simulate the window alone instead of window + skip."""
    from gear_dynamics.tracking.tracker import Tracker
    runs = _fitted_runs(monkeypatch)
    carried = _step_track(step_run)
    spans = {k: [span for went_on, span in runs if went_on == k] for k in (True, False)}
    assert _fields(carried) == _fields(step_result)                  # the default
    went_on = len(spans[True])
    simulated = sum(spans[True]) + sum(spans[False])
    monkeypatch.setattr(Tracker, 'carry', False)
    runs.clear()
    fresh = _step_track(step_run)
    spans = {k: [span for went_on, span in runs if went_on == k] for k in (True, False)}
    assert not spans[True]
    windows = len(carried.records)
    assert len(fresh.records) == windows > 15
    # Every window before the step but the first; once a change is found, the follower goes
    # on with each window's estimate (a new set each window: those start fresh).
    assert sum(1 for r in carried.records if _t(carried, r) < STEP_AT) - 1 <= went_on < windows
    assert sum(spans[False]) > 1.1 * simulated
    for a, b in zip(carried.records, fresh.records):
        assert (a.start_ns, a.end_ns, a.note) == (b.start_ns, b.end_ns, b.note)
        np.testing.assert_array_equal(a.determined, b.determined)
        np.testing.assert_array_equal(a.found, b.found)
        assert [x.text(0) for x in a.alarms] == [x.text(0) for x in b.alarms]
        assert np.all(np.abs(a.value - b.value) <= 1e-6 * b.se)
        assert np.allclose(a.se, b.se, rtol=1e-6, atol=0)


def test_after_a_chaotic_window_the_next_one_starts_fresh(step_run, monkeypatch):
    """Sensitivities that ran away in a window (a rattle: the window held as chaotic) would
    go on growing in the windows that carry them (10 minutes of operating changes: 84 % of
    the windows held so, against 9.7 % from fresh starts): the window after starts from the
    follower's state with the equilibrium's again, and the one after that goes on from it."""
    from gear_dynamics.tracking import tracker as T
    real_fit, fits = T.window_fit, []

    def fit(x, residual, slopes, max_se):
        fits.append(1)
        if len(fits) == 5:          # the fifth window (before the step): as if it ran away
            n = x.size
            return T.WindowFit(np.zeros(n, bool), x.copy(), np.zeros((0, 0)),
                               np.full(n, np.inf), 1.0, 1.0, residual.size, 0.0, True)
        return real_fit(x, residual, slopes, max_se)
    monkeypatch.setattr(T, 'window_fit', fit)
    runs = _fitted_runs(monkeypatch)
    res = _step_track(step_run)
    assert 'chaotic' in res.records[4].note
    assert [went_on for went_on, _ in runs[:7]] == [False, True, True, True, True, False, True]


def _fitted_runs(monkeypatch) -> list[tuple[bool, int]]:
    """The runs the windows' fits take, as they take them (a window's own, or the one made
    ahead for it): whether each went on from the last one's, and its samples."""
    from gear_dynamics.tracking.tracker import Tracker
    runs, real = [], Tracker._fit_at

    def counted(self, x, snap, script, end, t_meas, y, rms, first=False, tangents=None,
                run=None):
        runs.append((tangents is not None,
                     end - int(snap['n']) // self._follower.config.substeps))
        return real(self, x, snap, script, end, t_meas, y, rms, first, tangents, run)
    monkeypatch.setattr(Tracker, '_fit_at', counted)
    return runs


def test_the_twin_following_in_its_own_thread_gives_the_records_of_running_it_first(
        step_run, step_result):
    """The follower's events taken while it runs on another core (the default, its model
    run): the same records, to the bit, as from the events of its whole run collected first
    (its measurements and commands only, the model not run)."""
    first = track_bag(bag.read(step_run.bag), params_file.load(step_run.params),
                      TrackSettings(('gear.khm1', 'gear.ch')), TR.SIGNAL, TR.REMAPS,
                      follower_thread=False)
    assert len(first.records) > 10 and first.seconds == step_result.seconds
    assert _fields(first) == _fields(step_result)


def _followers() -> list:
    import threading
    return [t for t in threading.enumerate() if t.name == 'rig follower']


def test_what_the_follower_raises_is_raised_and_no_follower_outlives_the_command(
        step_run, monkeypatch):
    from gear_dynamics.realtime import VirtualGearPair
    real, calls = VirtualGearPair.run_commands_to_index, []

    def failing(self, index):
        calls.append(index)
        if len(calls) > 100:
            raise MemoryError('the follower fails at its 101st tick')
        return real(self, index)
    monkeypatch.setattr(VirtualGearPair, 'run_commands_to_index', failing)   # the thread's
    with pytest.raises(MemoryError, match='101st tick'):
        track_bag(bag.read(step_run.bag), params_file.load(step_run.params),
                  TrackSettings(('gear.khm1',)), TR.SIGNAL, TR.REMAPS)
    assert not _followers()
    monkeypatch.undo()

    def stop(_seconds):
        raise KeyboardInterrupt        # the user's Ctrl-C while the windows are fitted
    with pytest.raises(KeyboardInterrupt):
        track_bag(bag.read(step_run.bag), params_file.load(step_run.params),
                  TrackSettings(('gear.khm1',)), TR.SIGNAL, TR.REMAPS, progress=stop)
    assert not _followers()


def test_the_backlash_is_held_and_flagged_without_back_contact(step_run):
    """Drive flank only: the encoders' zero takes any shift of b; it is never drifted."""
    res = track_bag(bag.read(step_run.bag), params_file.load(step_run.params),
                    TrackSettings(('gear.backlash_half',)), TR.SIGNAL, TR.REMAPS)
    assert res.records and all(not r.determined[0] for r in res.records)
    before = [r for r in res.records if _t(res, r) < STEP_AT]
    assert before and all('not determined here, held: gear.backlash_half' in r.note
                          for r in before)
    # After the stiffness step (not tracked here) the model no longer follows: said, held.
    assert all('does not follow' in r.note for r in res.records if _t(res, r) > STEP_AT + 1)
    assert all(r.value[0] == PhysicalParams().backlash_half for r in res.records)
    assert not res.alarm_changes()


def test_a_signal_that_stops_is_said_and_the_windows_go_on(step_run, tmp_path):
    """The encoders' topic cut at 5 s: windows after it say so; the estimates are held."""
    from rosbags.rosbag2 import Reader, Writer
    cut = tmp_path / 'cut'
    with Reader(step_run.bag) as r, Writer(cut, version=9,
                                           storage_plugin=__import__('rosbags').rosbag2.
                                           StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=None,
                                        msgdef=c.msgdef.data, rihs01=c.digest)
                 for c in r.connections}
        start = None
        for c, t, data in r.messages():
            start = t if start is None else start
            if c.topic == TR.ENCODER_TOPIC and t - start > 5e9:
                continue
            w.write(conns[c.id], t, data)
    res = track_bag(bag.read(str(cut)), params_file.load(step_run.params),
                    TrackSettings(('gear.khm1',)), TR.SIGNAL, TR.REMAPS)
    late = [r for r in res.records if _t(res, r) > 6.0]
    assert late and all(r.note.startswith('no measured signal') for r in late)
    assert len({float(r.value[0]) for r in late}) == 1


def test_the_track_command_prints_the_alarm_and_writes_json_csv_and_plot(step_run, tmp_path,
                                                                         capsys):
    args = ['track', step_run.bag, '--params-file', step_run.params, '--signal', TR.SIGNAL,
            '-r', f'speed_measured:={TR.SPEED_TOPIC}', '-r', f'torque_measured:={TR.TORQUE_TOPIC}',
            '--track', 'gear.khm1', '--no-progress']
    assert main(args + ['--csv', str(tmp_path / 'w.csv'), '--plot',
                        str(tmp_path / 'w.png')]) == 0
    out = capsys.readouterr().out
    assert 'WARN gear.khm1 -' in out or 'ERROR gear.khm1 -' in out
    assert f'{tmp_path / "w.csv"}: written, {tmp_path / "w.png"}: written' in out
    assert (tmp_path / 'w.png').stat().st_size > 10_000
    rows = (tmp_path / 'w.csv').read_text().splitlines()
    assert rows[0].startswith('t_s,residual,points,level,gear.khm1,')
    # A window every 0.5 s from the first whole one (0.5 s and its 0.1 s lead-in) to the last
    # the signal covers.
    times = [float(row.split(',')[0]) for row in rows[1:]]
    assert times[0] == pytest.approx(1.0) and times[-1] == pytest.approx(SECONDS - 0.5)
    assert np.allclose(np.diff(times), 0.5)
    assert main(args + ['--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['alarm_changes'][0]['line'].split()[1] == 'gear.khm1'
    first = result['records'][0]['parameters']['gear.khm1']
    assert first['determined'] and first['se'] > 0


@pytest.mark.parametrize('flags, expected', [
    (['--track', 'gear.nope'], "track.parameters = 'gear.nope' is not allowed"),
    (['--window', '0.0003'], 'track.window = 0.0003 is not allowed: at least one mesh period'),
])
def test_bad_tracking_input_is_one_line(step_run, capsys, flags, expected):
    args = ['track', step_run.bag, '--params-file', step_run.params, '--signal', TR.SIGNAL,
            '-r', f'speed_measured:={TR.SPEED_TOPIC}', '-r', f'torque_measured:={TR.TORQUE_TOPIC}',
            '--no-progress']
    assert main(args + flags) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]


def test_the_windows_runs_made_ahead_give_the_records_of_each_window_running_its_own(
        step_run, step_result, monkeypatch):
    """Over a bag, the next window's first run goes on in a worker thread while this one is
    fitted (:class:`WindowsAhead`): the same records, to the bit, as each window making its
    own; most windows take the run made for them, and a window that goes another way (the
    step's change found: another gear set) drops it."""
    from gear_dynamics.tracking import ahead as A
    from gear_dynamics.tracking.tracker import Tracker
    made = []
    real_init = A.WindowsAhead.__init__

    def init(self):
        real_init(self)
        made.append(self)
    monkeypatch.setattr(A.WindowsAhead, '__init__', init)
    ahead = _step_track(step_run)
    assert _fields(ahead) == _fields(step_result)
    windows = len(ahead.records)
    assert len(made) == 1 and made[0].taken >= windows // 2 and made[0].dropped >= 1
    monkeypatch.setattr(Tracker, '_run_ahead', lambda self, begin, end, carried: None)
    own = _step_track(step_run)
    assert _fields(own) == _fields(step_result)
    assert not [t for t in threading.enumerate() if t.name.startswith('track windows')]


@pytest.mark.parametrize('step_at', [None, 0.0])
def test_a_twin_whose_model_faults_on_the_inputs_is_tracked_with_its_model_following(
        tmp_path, monkeypatch, step_at):
    """The follower runs the measurements and commands only: their events are a model run's
    up to its first fault. Where the model faults (a runaway limit tight enough that the
    torque reversal's impacts pass it), the bag is tracked again with the model following:
    the records of the model follower (what the live twin logs). Found by the tracker's own
    follower while it runs the reference set; after a change found before the fault (khm1
    10 % down from the start: the follower on the estimate), by the check of the model run
    after where the follower left it."""
    from gear_dynamics.offline import track as T
    from gear_dynamics.offline import twin as TW
    drive = TR.Profile(lambda t: np.full_like(t, 350.0),
                       lambda t: np.interp(t, [0, 4, 4.5, 5.5, 6, 9],
                                           [96.25, 96.25, -96.25, -96.25, 96.25, 96.25]))
    schedule = None if step_at is None else TR.step_schedule('khm1', step_at, 0.9)
    run = TR.rig_track_run(tmp_path, 8.0, seed=2, profile=drive, schedule=schedule)
    real = params_file.realtime_config

    def tight(values):
        cfg = real(values)
        object.__setattr__(cfg, 'runaway_limit', 1.2)     # below what the file may say
        return cfg
    monkeypatch.setattr(params_file, 'realtime_config', tight)
    values, settings_ = params_file.load(run.params), TrackSettings(('gear.khm1',))
    passes, checks = [], []
    real_pass, real_check = T._track_bag, TW.RigFollower.faults_after
    monkeypatch.setattr(T, '_track_bag', lambda *a, **k: passes.append(k) or real_pass(*a, **k))
    monkeypatch.setattr(TW.RigFollower, 'faults_after',
                        lambda self, *a: checks.append(real_check(self, *a)) or checks[-1])
    tracked = track_bag(bag.read(run.bag), values, settings_, TR.SIGNAL, TR.REMAPS)
    assert passes == [{}, {'model': True}]              # found: again, the model following
    assert checks == ([] if step_at is None else [True])
    modelled = real_pass(bag.read(run.bag), values, settings_, TR.SIGNAL, TR.REMAPS, None,
                         True, model=True)
    assert _fields(tracked) == _fields(modelled)
    assert any('faulted' in r.note for r in modelled.records)
    if step_at is not None:
        assert any(r.found.any() for r in modelled.records if _t(modelled, r) < 4.0)
    # The commands' events are not the model run's after its fault.
    rec = bag.read(run.bag)
    commands = TW.RigFollower(rec, values, TR.REMAPS, thread=False)
    model = TW.RigFollower(rec, values, TR.REMAPS, thread=False, model=True)
    assert commands.rest()[0] != model.rest()[0]
