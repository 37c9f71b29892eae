"""Measured inputs in the ROS-free core: the speed filter, stamps, delay, staleness, standstill.

A synthetic drive reports its speed with encoder noise, stamp jitter and a transport latency;
the twin must follow it at the sample of each stamp plus the delay, with the error the filter's
documentation states, the mesh phase continuous, and a run that replays bit for bit.
"""

import math

import numpy as np
import pytest

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.realtime.inputs import InputConfig, SpeedFilter

PHYS = PhysicalParams()
FS = RealtimeConfig().sample_rate


def drive(sim, speed_of, *, until, every=0.002, latency=0.005, jitter=1e-4, noise=0.0,
          seed=0, tick=0.01):
    """A drive reporting speed_of(t) every ``every`` s, stamps jittered, arriving ``latency``
    late, into ``sim`` stepped in ticks; returns (sample times s, mesh phase, measured stamps)."""
    rng = np.random.default_rng(seed)
    t_next, stamps, times, phases = every, [], [], []
    for k in range(1, int(round(until / tick)) + 1):
        now = k * tick
        while t_next + latency <= now:
            st = t_next + rng.uniform(-jitter, jitter)
            sim.measure_speed(int(round(st * 1e9)), speed_of(st) + noise * rng.standard_normal())
            stamps.append(st)
            t_next += every
        b = sim.advance_to(now)
        times.append(b.t)
        phases.append(b.mesh_phase)
    return np.concatenate(times), np.concatenate(phases), np.array(stamps)


def applied_speed(sim, t, phase):
    """Pinion speed from the mesh phase increments, at the midpoints (rad/s)."""
    return 0.5 * (t[1:] + t[:-1]), np.diff(phase) * FS / sim.scaling.z1


def twin(delay=0.02, tau=0.01, speed=300.0, **cfg):
    sim = VirtualGearPair(PHYS, speed, config=RealtimeConfig(**cfg),
                          inputs=InputConfig(delay=delay, speed_time_constant=tau))
    sim.anchor(0)
    return sim


def test_the_filter_follows_a_ramp_with_lag_r_tau_at_irregular_stamps():
    rng = np.random.default_rng(3)
    f, r, tau = SpeedFilter(0.01), 250.0, 0.01
    t = np.cumsum(rng.uniform(0.0005, 0.0035, 400))
    y = [f.update(int(round(s * 1e9)), r * s) for s in t]
    late = t > 20 * tau                     # the start transient is exp(-t / tau)
    np.testing.assert_allclose(r * t[late] - np.array(y)[late], r * tau, rtol=1e-6)
    g = SpeedFilter(0.0)
    assert [g.update(k, v) for k, v in ((1, 3.0), (2, 5.0))] == [3.0, 5.0]


def test_the_filter_reduces_white_noise_as_documented():
    rng = np.random.default_rng(4)
    f, tau, delta, sigma = SpeedFilter(0.02), 0.02, 0.001, 1.0
    y = np.array([f.update(k * 1_000_000, sigma * rng.standard_normal()) for k in range(40000)])
    assert np.std(y[1000:]) == pytest.approx(sigma * math.sqrt(delta / (2 * tau)), rel=0.1)


def test_a_measured_run_up_is_followed_to_the_filter_error_with_a_continuous_phase():
    r, d, tau, sigma, every = 200.0, 0.02, 0.01, 0.5, 0.002
    speed_of = lambda s: 300.0 + r * max(0.0, s - 0.1)        # noqa: E731
    sim = twin(d, tau)
    t, phase, _ = drive(sim, speed_of, until=1.0, every=every, noise=sigma)
    assert sim.speed_input.late == 0 and sim.speed_input.received > 400
    tm, w = applied_speed(sim, t, phase)
    dphi = np.diff(phase)
    # Continuous phase: each sample advances by speed * Z1 / fs, never a jump.
    assert np.all(dphi > 0) and np.abs(np.diff(dphi)).max() < 1e-3
    # Documented: the applied speed is the measured one delayed by d and lagged r*tau by the
    # filter; noise sigma * sqrt(every / (2 tau)) remains.
    steady = tm > 0.3
    expected = np.array([speed_of(x - d - tau) for x in tm[steady]])
    err = w[steady] - expected
    bound = sigma * math.sqrt(every / (2 * tau))
    assert abs(err.mean()) < 0.2 * bound
    assert err.std() == pytest.approx(bound, rel=0.25)


def test_stamps_not_arrival_set_the_sample():
    # The same measurements arriving 1 ms or 15 ms late give the same run bit for bit, as long
    # as the delay covers the latency.
    runs = []
    for latency in (0.001, 0.015):
        sim = twin(0.02, 0.005)
        t, phase, _ = drive(sim, lambda s: 350.0 + 100.0 * math.sin(5 * s), until=0.5,
                            latency=latency, jitter=0.0)
        runs.append(phase)
    np.testing.assert_array_equal(*runs)


def test_a_measured_run_replays_exactly_from_its_events():
    sim = twin()
    t, phase, _ = drive(sim, lambda s: 320.0 + 400.0 * s, until=0.4, noise=0.3)
    events = sim.take_events()
    assert any(e.kind == 'speed_ramp' for e in events)
    again = twin()
    b = again.replay(events, sim.sample_index)
    np.testing.assert_array_equal(b.mesh_phase, phase)


def test_late_measurements_apply_at_the_next_sample_and_are_counted():
    sim = twin(delay=0.0)
    drive(sim, lambda s: 310.0, until=0.1, latency=0.005)
    assert sim.speed_input.late > 0
    assert sim.pinion_speed == pytest.approx(310.0)


def test_out_of_order_stamps_are_dropped_and_counted():
    sim = twin()
    sim.measure_speed(10_000_000, 300.0)
    sim.measure_speed(5_000_000, 900.0)
    assert sim.speed_input.out_of_order == 1 and sim.speed_input.received == 1


def test_measured_torque_acts_at_the_sample_of_stamp_plus_delay():
    sim = twin(delay=0.01)
    sim.advance_to(0.005)
    sim.measure_torque(7_000_000, 150.0)       # acts at 17 ms = sample 340
    sim.advance_to(0.05)
    ev = [e for e in sim.take_events() if e.kind == 'torque']
    assert [(e.sample_index, e.value) for e in ev] == [(340, 150.0)]
    assert sim.torque == 150.0


def test_a_stale_input_holds_its_value_and_is_reported_once():
    sim = twin(delay=0.0, tau=0.0)
    sim.measure_speed(1_000_000, 330.0)
    sim.advance_to(0.1)
    assert sim.check_inputs(int(0.3e9)) == []
    assert sim.check_inputs(int(0.6e9)) == ['speed'] and sim.check_inputs(int(0.7e9)) == []
    sim.advance_to(0.7)
    assert sim.pinion_speed == pytest.approx(330.0) and sim.speed_input.stale_episodes == 1
    sim.measure_speed(int(0.7e9), 340.0)
    assert not sim.speed_input.stale


def test_run_down_to_standstill_settles_to_the_static_equilibrium():
    sim = VirtualGearPair(PHYS, 300.0, config=RealtimeConfig(speed_slew=1500.0))

    def run_to(t):
        return sim.advance_to_index(sim.sample_index_at(t), catch_up=False)

    run_to(0.05)
    sim.command_speed(0.0)
    run_to(3.0)
    b = run_to(3.1)
    assert sim.pinion_speed == 0.0 and np.ptp(b.mesh_phase) == 0.0
    # At rest the DTE is the static deflection of the load at the held mesh phase.
    # started at rest there, with nothing of the run-down's history.
    rest = VirtualGearPair(PHYS, 0.0)
    rest.state.clock[:] = sim.state.clock
    rest.reset()
    static = rest.advance_to_index(rest.sample_index_at(3.0), catch_up=False).dte
    np.testing.assert_allclose(b.dte, static[-1], rtol=1e-6)
    assert sim.order_amplitudes() is None
    # Below the threshold is standstill; a slow crawl above it still turns.
    sim.command_speed(0.01)
    run_to(3.2)
    assert sim.pinion_speed == 0.0
    sim.command_speed(0.5)
    run_to(3.5)
    assert sim.pinion_speed == pytest.approx(0.5)


def test_reverse_rotation_is_refused_with_the_reason_and_noise_at_rest_is_zero():
    sim = twin()
    with pytest.raises(ParameterError, match='reverse rotation is not modelled'):
        sim.command_speed(-5.0)
    with pytest.raises(ParameterError, match='reverse rotation'):
        sim.measure_speed(1_000_000, -3.0)
    assert sim.speed_input.received == 0
    sim.measure_speed(2_000_000, -0.02)          # encoder noise about standstill
    assert sim.speed_input.received == 1


def test_live_order_amplitudes_equal_the_fft_of_the_window():
    sim = VirtualGearPair(PHYS, 392.7)
    b = sim.advance_to_index(sim.sample_index_at(0.3), catch_up=False)
    orders = sim.order_amplitudes()
    amp = orders.amplitude
    # The window's whole mesh periods at constant speed: the order bins of a plain FFT.
    spp = FS * 2 * math.pi / (sim.scaling.z1 * sim.pinion_speed)     # samples per period
    phase = b.mesh_phase[-int(sim.config.window_periods * spp):]
    start = np.searchsorted(phase, math.ceil(phase[0] / (2 * math.pi)) * 2 * math.pi)
    periods = int((phase[-1] - phase[start]) / (2 * math.pi))
    n = int(round(periods * spp))
    x = b.dte[b.dte.size - phase.size + start:][:n]
    direct = 2 * np.abs(np.fft.rfft(x)) / n
    assert amp[0] == pytest.approx(direct[periods], rel=0.01)
    assert orders.mesh_hz == pytest.approx(sim.scaling.mesh_hz(392.7), rel=1e-6)
    assert amp[1] == pytest.approx(direct[2 * periods], rel=0.02)
    assert np.isnan(amp[-1])                     # order 5 is above fs / 4 here


def test_measurements_that_arrive_before_the_grid_is_anchored_still_act():
    """A rig streams before the node's first tick: those measurements act on the grid the
    first tick anchors (late, at once), and the ones after them at their stamps."""
    t0 = 1000.0
    sim = VirtualGearPair(PHYS, 392.7, inputs=InputConfig(delay=0.0, speed_time_constant=0.0))
    for k in range(1, 6):                       # stamped 1-5 ms before the anchor
        sim.measure_torque(int(round((t0 - 0.006 + k * 1e-3) * 1e9)), 100.0 + k)
        sim.measure_speed(int(round((t0 - 0.006 + k * 1e-3) * 1e9)), 400.0 + k)
    sim.anchor(int(t0 * 1e9))
    sim.measure_torque(int(round((t0 + 0.05) * 1e9)), 150.0)
    sim.advance_to(t0 + 0.04)
    assert sim.torque == 105.0 and sim.speed_target == 405.0
    assert sim.torque_input.late == 5 and sim.pending_measurements == (0, 1)
    sim.advance_to(t0 + 0.06)
    assert sim.torque == 150.0 and sim.pending_measurements == (0, 0)


def test_measurements_waiting_through_a_skip_act_at_their_stamps():
    """The grid skipping ahead (the caller lagged) does not hold back queued measurements."""
    sim = VirtualGearPair(PHYS, 392.7, inputs=InputConfig(delay=0.0))
    sim.anchor(0)
    sim.advance_to(0.1)
    sim.measure_torque(int(0.5e9), 140.0)
    sim.skip_to(2.0)
    sim.advance_to(2.01)
    assert sim.torque == 140.0 and sim.torque_input.late == 1


@pytest.mark.parametrize('jitter', [0.0, 0.1])
def test_a_regular_streams_gaps_are_counted_as_missing_even_before_its_period_is_known(jitter):
    from gear_dynamics.realtime.inputs import MeasuredInput
    rng = np.random.default_rng(3)
    slots = np.arange(5000)
    lost = {3, 4, 10, 200, 201, 202, 999, 4000}       # gaps in and after the first window
    stamps = 10**12 + slots * 1_000_000 + (rng.uniform(-jitter, jitter, slots.size)
                                           * 1_000_000).astype(np.int64)
    m = MeasuredInput()
    for k, st in zip(slots, stamps):
        if k not in lost:
            assert m.accept(int(st))
    assert m.period_ns == pytest.approx(1_000_000, rel=0.02)
    assert m.missing == len(lost) and m.received == slots.size - len(lost)
    assert m.received + m.missing == slots.size        # every slot taken or missing


def test_an_irregular_stream_has_no_period_and_nothing_missing():
    from gear_dynamics.realtime.inputs import MeasuredInput
    rng = np.random.default_rng(4)
    m = MeasuredInput()
    for st in np.cumsum(rng.exponential(1e6, 3000)).astype(np.int64) + 10**12:
        m.accept(int(st))
    assert m.period_ns is None and m.missing == 0


def test_a_stream_that_then_loses_most_of_its_messages_keeps_its_period_and_counts_them():
    """A node that falls behind takes bursts of a regular stream: the windows of what it takes
    are irregular, and the period known from before still counts every gap."""
    from gear_dynamics.realtime.inputs import MeasuredInput
    m = MeasuredInput()
    slots = list(range(200)) + [k for k in range(200, 20_000) if k % 100 < 3]
    for k in slots:
        m.accept(10**12 + k * 1_000_000)
    assert m.period_ns == 1_000_000
    assert m.received == len(slots) and m.received + m.missing == slots[-1] + 1


@pytest.mark.parametrize('cfg', [{}, {'torque_slew': 2000.0, 'speed_slew': 4000.0}],
                         ids=['steps', 'slewed'])
def test_the_commands_alone_come_due_as_in_the_model_run_and_log_its_events(cfg):
    """run_commands_to_index (a rig bag's follower) against run_to_index, the same deliveries:
    1 kHz speed and torque with jitter, late ones (latency past the delay), out-of-order ones,
    a speed command amid them (a ramp the planner makes at the slew rate); the same events, the
    same counters and pending points, the commands and the mesh clock to the bit. The model
    state stays behind: a model run from it is refused until a snapshot is restored."""
    from gear_dynamics.realtime.measured import ScheduleOnlyError
    rng = np.random.default_rng(11)
    n = 1500
    stamps = np.sort(np.round((np.arange(n) + rng.uniform(-0.3, 0.3, n)) * 1e6)).astype(int)
    stamps[400] = stamps[398]                                    # out of order: dropped
    arrive = stamps + rng.integers(4_400_000, 5_800_000, n)      # 4.4-5.8 ms, delay 5 ms
    speeds = 320.0 + 60.0 * np.sin(np.arange(n) / 300) + 0.3 * rng.standard_normal(n)
    torques = 96.25 + 30.0 * np.sign(np.sin(np.arange(n) / 90)) + rng.standard_normal(n)
    order = np.argsort(arrive, kind='stable')
    twins = [VirtualGearPair(PHYS, 320.0, config=RealtimeConfig(**cfg),
                             inputs=InputConfig(delay=0.005)) for _ in range(2)]
    for sim in twins:
        sim.anchor(0)
    start = twins[1].snapshot()
    i = 0
    for k in range(1, 160):
        now = k * 10_000_000
        while i < n and arrive[order[i]] <= now:
            j = order[i]
            for sim in twins:
                sim.measure_speed(int(stamps[j]), float(speeds[j]))
                sim.measure_torque(int(stamps[j]) + 300_000, float(torques[j]))
            i += 1
        if k == 80:
            for sim in twins:
                sim.command_speed(400.0)
        twins[0].run_to_index(twins[0].grid.last_at_or_before_ns(now))
        twins[1].run_commands_to_index(twins[1].grid.last_at_or_before_ns(now))
    model, schedule = twins
    events = model.take_events()
    assert {'speed_ramp', 'torque', 'speed'} <= {e.kind for e in events}
    assert model.speed_input.late > 0 and model.speed_input.out_of_order >= 1
    assert schedule.take_events() == events
    assert schedule.sample_index == model.sample_index
    assert (schedule.speed_input, schedule.torque_input) == (model.speed_input,
                                                             model.torque_input)
    assert schedule.pending_measurements == model.pending_measurements
    np.testing.assert_array_equal(schedule.commands.state, model.commands.state)
    np.testing.assert_array_equal(schedule.state.clock[:3], model.state.clock[:3])
    with pytest.raises(ScheduleOnlyError, match='commands only'):
        schedule.advance_to_index(schedule.sample_index + 5)
    with pytest.raises(ScheduleOnlyError):
        schedule.replay(events[:3], schedule.sample_index + 5)
    schedule.restore(start)
    schedule.replay(events, model.sample_index)
    assert schedule.snapshot() == model.snapshot()
