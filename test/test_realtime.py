"""The ROS-free real-time core: time grid, commands, ramps, phase continuity, health."""

import math

import numpy as np
import pytest

from gear_dynamics.model.gear_pair import LAMBDA
from gear_dynamics.model.params import DEFAULT_TORQUE, PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import check_step, RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.events import ReplayScript

PHYS = PhysicalParams()
RAMPING = RealtimeConfig(speed_slew=5000.0)


def run(chunks, cfg=RAMPING, commands=()):
    """Advance to sample 4000 in the given chunk sizes, applying commands at sample indices."""
    v = VirtualGearPair(PHYS, 392.7, config=cfg)
    pending = dict(commands)
    out, k = [], 0
    for c in chunks:
        k += c
        for at in sorted(i for i in pending if i <= k):
            out.append(v.advance_to_index(at))
            kind, value = pending.pop(at)
            (v.command_torque if kind == 'torque' else v.command_speed)(value)
        out.append(v.advance_to_index(k))
    return v, np.concatenate([b.dte for b in out]), np.concatenate([b.index for b in out])


def test_results_do_not_depend_on_how_the_run_is_cut_into_calls():
    cmds = [(500, ('speed', 480.0)), (1700, ('torque', 150.0)), (2600, ('speed', 400.0))]
    _, a, ia = run([4000], commands=cmds)
    _, b, ib = run([7, 193, 1, 999, 800, 2000], commands=cmds)
    assert ia.tolist() == list(range(1, 4001)) and ib.tolist() == ia.tolist()
    np.testing.assert_array_equal(a, b)


def test_speed_ramp_is_slew_limited_lands_exactly_and_keeps_the_phase_continuous():
    cfg = RealtimeConfig(speed_slew=4000.0)       # rad/s^2
    v = VirtualGearPair(PHYS, 392.7, config=cfg)
    v.advance_to_index(10)
    v.command_speed(472.7)                        # +80 rad/s: 20 ms at 4000 rad/s^2
    phases, speeds = [], []
    for k in range(11, 700):
        b = v.advance_to_index(k)
        phases.append(b.mesh_phase[-1])
        speeds.append(v.pinion_speed)
    speeds = np.array(speeds)
    dv = np.diff(speeds) * cfg.sample_rate
    assert dv.max() <= 4000.0 * (1 + 1e-9)           # never faster than the slew limit
    # Lands exactly on the commanded mesh frequency (rad/s only to rounding of the conversion).
    assert v.state.omega_h == v.scaling.omega_h(472.7)
    assert speeds[-1] == pytest.approx(472.7, rel=1e-12)
    ramp_samples = np.count_nonzero(np.diff(speeds) > 0)
    assert ramp_samples == pytest.approx(0.02 * cfg.sample_rate, abs=1)
    # Phase: its increments follow the speed smoothly, with no jump anywhere.
    dphi = np.diff(phases)
    expected = PHYS.geometry.z1 * 0.5 * (speeds[1:] + speeds[:-1]) / cfg.sample_rate
    np.testing.assert_allclose(dphi, expected, rtol=1e-9)


def test_step_commands_apply_at_the_next_sample_and_limits_reject():
    v = VirtualGearPair(PHYS, 392.7)
    v.advance_to_index(100)
    v.command_torque(-200.0)
    assert v.torque == pytest.approx(DEFAULT_TORQUE)      # not before the next boundary
    b = v.advance_to_index(101)
    assert b.torque == -200.0 and v.torque == -200.0
    for bad in (math.nan, math.inf, -math.inf, 1e9, '5', None):
        with pytest.raises(ParameterError) as e:
            v.command_torque(bad)
        assert 'torque_command' in str(e.value)
    for bad in (-1.0, 1e6, math.nan):
        with pytest.raises(ParameterError, match='speed_command'):
            v.command_speed(bad)
    assert v.torque_target == -200.0 and v.speed_target == 392.7


def test_torque_slew_ramps_per_sample():
    v = VirtualGearPair(PHYS, 392.7, config=RealtimeConfig(torque_slew=20000.0))  # N*m/s
    v.command_torque(DEFAULT_TORQUE + 100.0)
    torques = [v.advance_to_index(k).torque for k in range(1, 120)]
    steps = np.diff([DEFAULT_TORQUE] + torques)
    assert steps.max() == pytest.approx(1.0)        # 20000 N*m/s / 20000 samples/s
    assert torques[-1] == DEFAULT_TORQUE + 100.0


def test_catch_up_is_bounded_and_skip_moves_the_grid():
    v = VirtualGearPair(PHYS, 392.7, config=RealtimeConfig(max_catch_up=0.05))
    b = v.advance_to(10.0)                          # 10 s behind: only 50 ms integrated
    assert b.t.size == 1000 and b.lag == pytest.approx(9.95)
    skipped = v.skip_to(10.0)
    assert skipped == 199000 and v.time == pytest.approx(10.0)
    assert v.advance_to(10.01).t.size == 200


def test_unstable_step_is_refused_with_the_reason():
    stiff = PHYS.replace(K_1x=1e13)
    with pytest.raises(ParameterError, match='h\\*w_max'):
        check_step(stiff, RealtimeConfig())
    assert check_step(stiff, RealtimeConfig(substeps=64)) < 2.0


def test_runaway_state_is_reset_and_never_returned():
    v = VirtualGearPair(PHYS, 392.7)
    v.advance_to_index(100)
    v.state.y[LAMBDA] = np.inf                      # the DTE itself blows up
    b = v.advance_to_index(200)
    assert b.reset and v.health.resets == 1 and 'non-finite' in v.health.last_reset_reason
    assert np.all(np.isfinite(b.dte))
    assert v.state.is_finite()


def test_snapshot_restore_continues_exactly():
    a = VirtualGearPair(PHYS, 392.7, config=RealtimeConfig(speed_slew=3000.0))
    a.advance_to_index(300)
    a.command_speed(450.0)
    a.advance_to_index(310)                         # in the middle of a ramp
    snap = a.snapshot()
    b = VirtualGearPair(PHYS, 100.0, config=RealtimeConfig(speed_slew=3000.0))
    b.restore(snap)
    np.testing.assert_array_equal(a.advance_to_index(900).dte, b.advance_to_index(900).dte)


def test_the_load_has_one_owner_and_never_goes_stale():
    """The applied torque is in the packed scalars and in params.f_1m alike, through a ramp."""
    v = VirtualGearPair(PHYS, 400.0, torque=50.0, config=RealtimeConfig(torque_slew=2000.0))
    v.advance_to_index(100)
    v.command_torque(150.0)
    for index in (150, 200, 400, 2000):
        v.advance_to_index(index)
        assert v.params.f_1m == v.engine.model.load == v.scaling.f_1m(v.torque)
    assert v.torque == 150.0


def test_command_shaper_plans_ramps_on_whole_samples():
    from gear_dynamics.realtime.commands import CommandShaper
    c = CommandShaper(torque=0.0, torque_target=10.0, speed_target=0.0)
    # Torque: 4 N*m per sample -> segments of one sample (4 steps) until the target is reached.
    seen = []
    for _ in range(4):
        seg = c.next_segment(400, 0, 4, 4.0, 1.0, 1.0, math.inf, 0.01)
        seen.append((seg.torque, seg.steps))
    assert seen == [(4.0, 4), (8.0, 4), (10.0, 400), (10.0, 400)]
    # Speed: from omega_h 1.0 to 1.5 at 0.5 per tau with h = 0.01: 100 steps = 25 samples.
    n, omega = 0, 1.0
    while True:
        seg = c.next_segment(32, n, 4, math.inf, omega, 1.5, 0.5, 0.01)
        assert seg.steps % 4 == 0 and seg.omega_start is None
        n += seg.steps
        omega += seg.alpha * seg.steps * 0.01
        if seg.omega_end is not None:
            break
    assert n == 100 and seg.omega_end == 1.5 and abs(omega - 1.5) < 1e-12
    assert c.ramp is None
    # Without a slew limit a speed change is a step at the segment's start.
    seg = c.next_segment(32, n, 4, math.inf, 1.5, 2.0, math.inf, 0.01)
    assert seg.omega_start == 2.0 and seg.alpha == 0.0 and seg.steps == 32


def test_a_replay_steps_measured_inputs_slews_and_faults_exactly_as_the_ticks_did():
    """The compiled replay of a run's events (one kernel call for all of them) against the run
    itself, stepped tick by tick with measurements queued in Python: noisy 1 kHz speeds and
    torques, a torque reversal through its slew limit, and a runaway restarted mid-run."""
    from gear_dynamics.realtime.inputs import InputConfig
    cfg = RealtimeConfig(torque_slew=3000.0, speed_slew=4000.0)
    inputs = InputConfig(delay=0.005, speed_time_constant=0.005)

    def twin():
        v = VirtualGearPair(PHYS, 380.0, config=cfg, inputs=inputs)
        v.anchor(0)
        return v

    live, rng, parts, kicked = twin(), np.random.default_rng(5), [], 0
    for k in range(1, 61):                          # 60 ticks of 10 ms
        for j in range(10):
            stamp = (k - 1) * 10_000_000 + j * 1_000_000
            live.measure_speed(stamp, 380.0 + 60.0 * stamp * 1e-9 + 0.3 * rng.standard_normal())
            live.measure_torque(stamp, (96.25 if k < 30 else -96.25) + rng.standard_normal())
        if k == 45:
            kicked = live.sample_index
            live.state.y[LAMBDA] = 1e6              # far beyond the runaway limit
        parts.append(live.advance_to_index(live.sample_index_at(k * 0.01)))
    events = live.take_events()
    assert {e.kind for e in events} >= {'torque', 'speed_ramp', 'fault'}
    assert live.health.resets == 1 and 'runaway' in live.health.last_reset_reason
    again = twin()
    first = again.replay([e for e in events if e.sample_index < kicked], kicked)
    again.state.y[LAMBDA] = 1e6
    rest = again.replay([e for e in events if e.sample_index >= kicked], live.sample_index)
    assert again.health.resets == 1
    assert again.health.last_reset_reason == live.health.last_reset_reason
    for field in ('dte', 'mesh_phase', 'mesh_force', 'state'):
        np.testing.assert_array_equal(
            np.concatenate([getattr(first, field), getattr(rest, field)]),
            np.concatenate([getattr(b, field) for b in parts]), err_msg=field)
    assert again.torque == live.torque and again.commands.ramp == live.commands.ramp
    assert again.params.f_1m == again.engine.model.load == again.scaling.f_1m(again.torque)
    # A fit's replay: the script prepared once, one output with its stamps and phase; the
    # same samples as the batch, bit for bit, again and again.
    script = ReplayScript.of([e for e in events if e.sample_index < kicked])
    whole = twin().replay(script, kicked)
    for quantity in VirtualGearPair.SERIES:
        t_ns, series, phase = twin().replay_series(script, kicked, quantity)
        np.testing.assert_array_equal(t_ns, whole.t_ns)
        np.testing.assert_array_equal(series, getattr(whole, quantity), err_msg=quantity)
        np.testing.assert_array_equal(phase, whole.mesh_phase)
    np.testing.assert_array_equal(whole.dte, first.dte)
    with pytest.raises(ValueError, match='one of dte'):
        twin().replay_series(script, kicked, 'state')


def test_a_replay_with_measurements_pending_takes_its_events_one_by_one_then_compiled():
    """Measurements queued before a replay are applied between its events as a live run does:
    the replay takes events one at a time while any is pending, then the rest in one kernel
    call; the same samples as applying every event by hand."""
    from gear_dynamics.realtime.inputs import InputConfig
    cfg = RealtimeConfig(torque_slew=3000.0)

    def twin():
        v = VirtualGearPair(PHYS, 380.0, config=cfg, inputs=InputConfig(delay=0.004))
        v.anchor(0)
        return v

    events = [RunEvent(40 * k, 'torque', 0, value=96.25 + 5.0 * (-1) ** k) for k in range(1, 9)]
    pending, by_hand = twin(), twin()
    for v in (pending, by_hand):
        v.measure_speed(1_000_000, 390.0)              # due at sample 100, amid the events
    out = pending.replay(ReplayScript.of(events), 400)
    rows = []
    for e in events:
        rows.append(by_hand.advance_to_index(e.sample_index))
        by_hand.command_torque(e.value)
    rows.append(by_hand.advance_to_index(400))
    np.testing.assert_array_equal(out.dte, np.concatenate([b.dte for b in rows]))
    assert pending.pinion_speed == by_hand.pinion_speed != 380.0


def test_a_gear_set_changed_mid_run_keeps_the_physical_speed_and_state():
    """A stiffness change on the fly, with a measured speed ramping: the run goes on as a run
    of the new set would (its mesh phase and speed physical, not dimensionless in the old
    set's scales), so a tracker compares a changed pair with the new set and finds it equal.

    Before the fix the mesh speed jumped by sqrt(0.9) with omega_n at the change, and the
    phase kept the offset: 16 % rms of the TE apart for good.
    """
    from gear_dynamics.realtime.inputs import InputConfig
    from gear_dynamics.settings.fit_keys import with_values
    p0 = PhysicalParams()
    p1 = with_values(p0, ['khm1'], [0.9 * p0.khm1])
    rng = np.random.default_rng(1)
    n = 3000
    s = np.arange(n) / 1000
    stamps = 10**18 + np.round(s * 1e9).astype(np.int64)
    speed = 350 * (1 + 0.03 * np.sin(2 * np.pi * s / 7)) + 0.3 * rng.standard_normal(n)
    sims = [VirtualGearPair(p, 350.0, torque=96.25, inputs=InputConfig(delay=0.005))
            for p in (p0, p1)]
    for v in sims:
        v.anchor(int(stamps[0]))
    i, outs = 0, ([], [])
    for k in range(1, 300):
        now = int(stamps[0]) + k * 10_000_000
        while i < n and stamps[i] <= now:
            for v in sims:
                v.measure_speed(int(stamps[i]), float(speed[i]))
            i += 1
        if k == 50:
            sims[0].set_physical(p1)
        for v, out in zip(sims, outs):
            out.append(v.advance_to_index(v.grid.last_at_or_before_ns(now),
                                          catch_up=False).rotation_te)
    a, b = (np.concatenate(o) for o in outs)
    late = slice(a.size - 20000, None)                 # the last second
    assert np.sqrt(np.mean((a[late] - b[late]) ** 2)) < 1e-9 * np.std(b[late])
    assert sims[0].state.clock[1] == pytest.approx(sims[1].state.clock[1], abs=1e-5)


def test_gear_changes_amid_measured_speed_ramps_leave_the_mesh_phase_alone():
    """The mesh phase integrates the speed alone: a follower replaying a measured run's ramps
    with its stiffness changed every 0.1 s (a tracker's follower) keeps the phase the run had,
    to rounding. A ramp's goal carried as goal * rate was one rounding off the planner's, which
    then planned the ramp again at its slew rate: ~1e-5 rad a change, kept for good."""
    from gear_dynamics.realtime.inputs import InputConfig
    from gear_dynamics.settings.fit_keys import with_values
    p0 = PhysicalParams()
    rng = np.random.default_rng(4)
    n = 3000
    s = np.arange(n) / 1000
    stamps = 10**18 + np.round(s * 1e9).astype(np.int64)
    speed = 350 * (1 + 0.03 * np.sin(2 * np.pi * s / 3)) + 0.3 * rng.standard_normal(n)
    run = VirtualGearPair(p0, 350.0, torque=96.25, inputs=InputConfig(delay=0.005))
    run.anchor(int(stamps[0]))
    start = run.snapshot()
    i, phases = 0, {}
    for k in range(1, 300):
        now = int(stamps[0]) + k * 10_000_000
        while i < n and stamps[i] <= now:
            run.measure_speed(int(stamps[i]), float(speed[i]))
            i += 1
        run.run_to_index(run.grid.last_at_or_before_ns(now))
        phases[run.sample_index] = run.state.clock[1]
    events = run.take_events()
    follower = VirtualGearPair.from_snapshot(p0, start, run.config)
    for k, index in enumerate(list(phases)[9::10]):
        follower.replay_to([e for e in events if follower.sample_index < e.sample_index <= index],
                           index)
        assert follower.commands.ramp is not None          # amid a ramp, as a follower is
        follower.set_physical(with_values(p0, ['khm1'], [p0.khm1 * (1 + 0.01 * (k % 7))]))
    assert abs(follower.state.clock[1] - phases[follower.sample_index]) < 1e-8


def test_a_marked_script_keeps_the_state_a_replay_to_its_sample_has():
    """ReplayScript.marked: where the replay passes the mark (after the events at its sample)
    it keeps the snapshot a replay of the events up to that sample would end in, bit for bit,
    and the run itself goes on unchanged; a mark past the end keeps nothing."""
    from gear_dynamics.realtime.events import ReplayScript
    from gear_dynamics.realtime.inputs import InputConfig
    p0 = PhysicalParams()
    rng = np.random.default_rng(7)
    stamps = 10**18 + np.arange(400) * 1_000_000
    run = VirtualGearPair(p0, 350.0, torque=96.25, inputs=InputConfig(delay=0.005))
    run.anchor(int(stamps[0]))
    start = run.snapshot()
    for t in stamps:
        run.measure_speed(int(t), 350.0 + rng.standard_normal())
        run.measure_torque(int(t), 96.25 + rng.standard_normal())
    run.run_to_index(run.grid.last_at_or_before_ns(int(stamps[-1])))
    events = run.take_events()
    end = run.sample_index
    mark = next(e.sample_index for e in events if e.sample_index > end // 2)   # an event's own
    marked = VirtualGearPair.from_snapshot(p0, start, run.config)
    marked.replay_to(ReplayScript.of(events).marked(mark), end)
    upto = VirtualGearPair.from_snapshot(p0, start, run.config)
    upto.replay_to([e for e in events if e.sample_index <= mark], mark)
    assert marked.marks == {mark: (upto.snapshot(), None)}
    assert marked.snapshot() == run.snapshot()
    past = VirtualGearPair.from_snapshot(p0, start, run.config)
    past.replay_to(ReplayScript.of(events).marked(end + 5), end)
    assert past.marks == {} and past.snapshot() == run.snapshot()


def test_samples_on_demand_are_the_batch_bit_for_bit():
    """advance_samples is advance_to_index with its outputs computed when asked: the batch of
    its samples, and the last sample's outputs alone, are the batch's floats, through a gear
    change (the samples keep the set they ran with)."""
    a = VirtualGearPair(PhysicalParams(), 330.0)
    b = VirtualGearPair(PhysicalParams(), 330.0)
    soft = PhysicalParams(khm1=1.7e8, e_r=(20e-6, 3e-6))
    for k, n in enumerate((7, 20, 1, 33, 20, 200)):
        if k == 3:
            a.set_physical(soft)
            b.set_physical(soft)
        batch = a.advance_to_index(a.sample_index + n, catch_up=False)
        samples = b.advance_samples(b.sample_index + n)
        if k == 2:
            b.set_physical(PhysicalParams(khm1=2.2e8))   # after the samples were taken
            a.set_physical(PhysicalParams(khm1=2.2e8))
        again = samples.batch(batch.pinion_speed, batch.torque, batch.lag)
        for field in ('index', 't_ns', 'dte', 'dte_rate', 'mesh_force', 'rotation_te',
                      'mesh_phase', 'bearing_force', 'state'):
            np.testing.assert_array_equal(getattr(again, field), getattr(batch, field))
        for q in ('dte', 'dte_rate', 'mesh_force', 'rotation_te'):
            assert samples.last(q) == getattr(batch, q)[-1]
        np.testing.assert_array_equal(samples.last_bearing_force(), batch.bearing_force[-1])
        assert samples.last_phase == batch.mesh_phase[-1]
    assert a.window_summary() == b.window_summary()


def test_an_event_log_gives_the_script_of_any_stretch_as_replay_script_builds_it():
    """EventLog (a tracker's events): the script of every stretch equals ReplayScript.of of
    the same events (followed runs' arrays, a gear change and a reset amid them, faults), through
    the oldest let go and the log compacted; events out of sample order are refused."""
    from gear_dynamics.realtime.events import EventLog, FollowedEvents, ReplayScript
    rng = np.random.default_rng(2)
    kinds = ['torque', 'speed', 'speed_ramp', 'fault', 'gear', 'reset']
    events = [RunEvent(int(i), str(rng.choice(kinds, p=[.4, .2, .3, .04, .03, .03])), 0,
                       value=float(rng.normal()), samples=int(rng.integers(1, 9)))
              for i in np.sort(rng.integers(0, 500, 300))]

    def flat(script):
        out = []
        for item in script.items:
            if isinstance(item, FollowedEvents):
                out.append((item.events, item.kinds.tolist(), item.index.tolist(),
                            item.values.tolist(), item.ends.tolist()))
            else:
                out.append(item)
        return out
    log = EventLog()
    for lo in range(0, 300, 37):
        log.extend(events[lo:lo + 37])
        held = min(300, lo + 37)
        first = held - len(log)                  # the first event still held
        for a, b in [(0, len(log)), (3, len(log) - 2), (len(log) // 2, len(log)), (5, 5)]:
            assert flat(log.script(a, b)) == flat(ReplayScript.of(events[first + a:first + b]))
        assert log.count_upto(events[first + 10].sample_index) == sum(
            e.sample_index <= events[first + 10].sample_index for e in events[first:held])
        assert log.take(20) == events[first:first + 20]
    assert log.last_index == events[-1].sample_index and len(log) == 300 - 20 * 9
    log.extend([RunEvent(events[-1].sample_index - 1, 'torque', 0, value=1.0)])
    with pytest.raises(ValueError, match='order'):
        log.count_upto(0)                       # found when next asked for
    assert len(log) == 300 - 20 * 9             # and not taken
