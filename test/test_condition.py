"""The condition indicators on signals of known value, and the time-synchronous average."""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gear_dynamics.dsp.condition import (
    index_slope,
    indicators,
    kurtosis,
    order_amplitudes,
    response_period,
    subharmonic_orders,
    synchronous_average,
    SynchronousAverage,
)

Z = 36
N = 16 * Z
THETA = 2 * np.pi * np.arange(N) / N


def tone(order: int, amp: float = 1.0, phase: float = 0.0) -> np.ndarray:
    return amp * np.cos(order * THETA + phase)


def test_moments_of_a_cosine() -> None:
    # mean cos^4 / (mean cos^2)^2 = (3/8) / (1/4); cos^6: (5/16) / (1/8).
    x = tone(5)
    assert kurtosis(x) == pytest.approx(1.5, abs=1e-12)
    i = indicators(tone(Z) + tone(7, 0.1), Z)
    assert i.fm4 == pytest.approx(1.5, abs=1e-9)           # d is the order-7 tone alone
    assert i.m6a == pytest.approx(2.5, abs=1e-9)


def test_order_amplitudes_are_exact() -> None:
    x = 0.7 + tone(3, 2.0, 0.4) + tone(Z, 1.5, -1.0) + tone(N // 2, 0.25)
    amp = order_amplitudes(x)
    assert amp[0] == pytest.approx(0.7, abs=1e-12)
    assert amp[3] == pytest.approx(2.0, abs=1e-12)
    assert amp[Z] == pytest.approx(1.5, abs=1e-12)
    assert amp[N // 2] == pytest.approx(0.25, abs=1e-12)
    assert amp[[1, 2, 4, Z + 1]] == pytest.approx(0.0, abs=1e-12)


def test_rms_crest_factor_and_kurtosis_of_the_tsa_without_its_mean() -> None:
    i = indicators(3.0 + tone(Z, 2.0), Z)
    assert i.rms == pytest.approx(math.sqrt(2.0), abs=1e-12)
    assert i.crest_factor == pytest.approx(math.sqrt(2.0), abs=1e-12)
    assert i.kurtosis == pytest.approx(1.5, abs=1e-12)
    assert i.fm0 == pytest.approx(4.0 / 2.0, abs=1e-12)     # peak-to-peak over sum of harmonics


def test_fm0_sums_every_mesh_harmonic() -> None:
    x = tone(Z, 1.0) + tone(2 * Z, 0.5) + tone(5 * Z, 0.25)
    assert indicators(x, Z).fm0 == pytest.approx(np.ptp(x) / 1.75, abs=1e-12)


def test_ser_is_the_six_sidebands_each_side_over_mesh_order_1() -> None:
    sidebands = {Z + n: 0.01 * n for n in range(1, 7)} | {Z - n: 0.02 * n for n in range(1, 7)}
    x = tone(Z, 2.0) + tone(2 * Z, 0.7) + tone(Z + 7, 0.5) + tone(3, 0.3)
    for k, a in sidebands.items():
        x = x + tone(k, a, 0.1 * k)
    assert indicators(x, Z).ser == pytest.approx(sum(sidebands.values()) / 2.0, abs=1e-12)


def test_the_difference_signal_drops_the_first_sidebands_only() -> None:
    x = tone(Z) + tone(Z + 1, 0.5) + tone(2 * Z - 1, 0.3) + tone(Z + 2, 0.2)
    assert indicators(x, Z).fm4 == pytest.approx(1.5, abs=1e-9)   # the Z + 2 tone alone
    assert indicators(x + tone(4, 0.2), Z).fm4 == pytest.approx(
        kurtosis(tone(Z + 2, 0.2) + tone(4, 0.2)), abs=1e-9)


def test_na4_is_the_residual_kurtosis_over_the_runs_mean_variance() -> None:
    x = tone(Z) + tone(2 * Z, 0.4) + tone(5, 0.2)              # residual: the order-5 tone
    assert indicators(x, Z).na4 == pytest.approx(1.5, abs=1e-9)
    # A run whose earlier residuals had twice this variance: 1.5 / 4.
    assert indicators(x, Z, residual_variance=2 * 0.02).na4 == pytest.approx(0.375, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, Z), st.floats(2.0, 3.0))
@example(7, 2.5).via("the issue's pinion tooth 7")
@example(Z, 2.5).via('the last tooth wraps to the start of the revolution')
def test_the_peak_tooth_is_the_tooth_engaged_at_the_residuals_peak(tooth: int,
                                                                   eps: float) -> None:
    # A narrow bump at the middle of the tooth's engagement: mesh cycle (tooth - 1) + eps / 2.
    x_mid = ((tooth - 1) + eps / 2) % Z
    cycles = np.arange(N) * Z / N
    dist = (cycles - x_mid + Z / 2) % Z - Z / 2
    bump = 0.05 * np.exp(-(dist / 0.15) ** 2)
    i = indicators(tone(Z) + bump, Z, contact_ratio=eps)
    assert i.tsa_peak_tooth == tooth


def test_a_subharmonic_is_left_out_and_a_fault_is_not() -> None:
    # A period-6 response of Z = 36 puts energy at shaft orders 6k: 30 and 42 are sidebands.
    assert subharmonic_orders(Z, 6, N)[:7].tolist() == [6, 12, 18, 24, 30, 42, 48]
    sub = tone(Z) + tone(30, 0.3) + tone(42, 0.3) + tone(6, 0.2)
    naive, aware = indicators(sub, Z), indicators(sub, Z, subharmonic_period=6)
    assert naive.ser == pytest.approx(0.6, abs=1e-12)
    assert aware.ser == pytest.approx(0.0, abs=1e-12) and 30 in aware.excluded_orders
    fault = sub + tone(Z + 1, 0.05) + tone(Z - 2, 0.04)
    assert indicators(fault, Z, subharmonic_period=6).ser == pytest.approx(0.09, abs=1e-12)
    # Z / gcd(Z, n): the gear (40 teeth) of the same response has whole orders 20k only.
    assert subharmonic_orders(40, 6, 640)[:3].tolist() == [20, 60, 100]


@pytest.mark.parametrize('period', [1, 2, 3, 6])
def test_response_period(period: int) -> None:
    rng = np.random.default_rng(3)
    base = rng.standard_normal(period)
    seq = np.tile(base, 400 // period + 1)[:400] + 1e-4 * rng.standard_normal(400)
    assert response_period(seq, 1.0) == period
    assert response_period(rng.standard_normal(400), 1.0) == 0


def _shaft_signal(angle: np.ndarray) -> np.ndarray:
    return (np.cos(Z * angle) + 0.3 * np.cos(2 * Z * angle + 0.2)
            + 0.05 * np.exp(-(((angle % (2 * np.pi)) - 1.0) / 0.05) ** 2))


def test_the_tsa_recovers_the_shaft_signal_and_averages_the_rest_out() -> None:
    # A speed that varies by 20 % over the run, samples at 40 per mesh period on average.
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, 200_000)
    angle = 2 * np.pi * (55.0 * t + 5.0 * t**2) + 0.3
    noise = 0.2 * np.sin(2 * np.pi * 1234.5 * t) + 0.01 * rng.standard_normal(t.size)
    tsa, revs = synchronous_average(angle, _shaft_signal(angle) + noise, Z)
    assert revs == 59
    err = tsa - _shaft_signal(THETA)
    # What is not synchronous (rms 0.14) averages down over the revolutions.
    assert np.sqrt(np.mean(err**2)) < 0.03 and np.abs(err).max() < 0.06
    clean, _ = synchronous_average(angle, _shaft_signal(angle), Z)
    np.testing.assert_allclose(clean, _shaft_signal(THETA), atol=1e-5)   # the resampling


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(1, 19_999), min_size=1, max_size=6, unique=True))
@example([10]).via('a block shorter than a revolution')
def test_the_tsa_does_not_depend_on_how_the_samples_are_cut(cuts: list[int]) -> None:
    t = np.linspace(0.0, 0.2, 20_000)
    angle = 2 * np.pi * 56.0 * t
    x = _shaft_signal(angle)
    whole, revs = synchronous_average(angle, x, Z)
    avg = SynchronousAverage(Z)
    edges = [0, *sorted(cuts), t.size]
    for a, b in zip(edges[:-1], edges[1:]):
        avg.feed(angle[a:b], x[a:b])
    assert avg.revolutions == revs
    np.testing.assert_allclose(avg.tsa, whole, atol=1e-6)


def test_a_standstill_or_a_nan_angle_is_left_out_not_a_crash():
    # Found by the node's fuzz test: a speed command of 0 holds the mesh phase.
    t = np.linspace(0.0, 0.2, 20_000)
    angle = 2 * np.pi * 56.0 * t
    held = np.concatenate([angle[:5000], np.full(1000, angle[4999]), angle[5000:]])
    x = _shaft_signal(held)
    held[7000] = np.nan                             # and a damaged sample
    avg = SynchronousAverage(Z)
    for a, b in ((0, 5500), (5500, held.size)):
        avg.feed(held[a:b], x[a:b])
    whole, revs = synchronous_average(angle, _shaft_signal(angle), Z)
    assert avg.revolutions == revs
    np.testing.assert_allclose(avg.tsa, whole, atol=1e-5)     # the NaN's gap: one point


def test_the_live_monitor_restarts_its_record_after_a_standstill():
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime import VirtualGearPair
    from gear_dynamics.realtime.condition import ConditionMonitor
    sim = VirtualGearPair(PhysicalParams(), 353.4)
    monitor = ConditionMonitor(sim.phys, 0.3)
    records = []
    for k in range(1, 301):
        if k == 100:
            sim.command_speed(0.0)                  # to standstill at once (no slew limit)
        if k == 140:
            sim.command_speed(353.4)
        r = monitor.feed(sim.advance_to_index(k * 200, catch_up=False))
        if r is not None:
            records.append(r.t_ns * 1e-9)
    # Stopped from 1.0 to 1.4 s: the record in progress is dropped; the next takes 0.3 s after.
    assert [round(t, 2) for t in records[:4]] == [0.31, 0.62, 0.93, 1.7]


def test_the_live_monitors_block_seams_do_not_show_in_a_healthy_tsa():
    # A healthy period-1 TSA's difference signal is ~1e-13 of the signal: a seam of the
    # 0.1 s blocks would dominate its kurtosis (FM4 445 with a 4-sample margin, found live).
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime import VirtualGearPair
    from gear_dynamics.realtime.condition import ConditionMonitor
    sim = VirtualGearPair(PhysicalParams(), 353.4)
    monitor = ConditionMonitor(sim.phys, 1.0)
    records = [r for k in range(1, 401)
               if (r := monitor.feed(sim.advance_to_index(k * 200, catch_up=False)))]
    assert len(records) == 3
    for r in records[1:]:                           # after the start's transient
        for shaft in ('pinion', 'gear'):
            assert r.shafts[shaft].ser < 1e-5 and 2.0 < r.shafts[shaft].fm4 < 3.5


def _slope_reference(y: np.ndarray) -> np.ndarray:
    """index_slope's stencils written with numpy slices (what the compiled pass replaced)."""
    n = y.size
    out = np.empty(n)
    out[2:-2] = (y[:-4] - 8.0 * y[1:-3] + 8.0 * y[3:-1] - y[4:]) / 12.0
    if n > 6:
        out[3:-3] = (-y[:-6] + 9.0 * y[1:-5] - 45.0 * y[2:-4] + 45.0 * y[4:-2]
                     - 9.0 * y[5:-1] + y[6:]) / 60.0
    f, g = y[:5], y[-5:][::-1]
    out[0] = (-25.0 * f[0] + 48.0 * f[1] - 36.0 * f[2] + 16.0 * f[3] - 3.0 * f[4]) / 12.0
    out[1] = (-3.0 * f[0] - 10.0 * f[1] + 18.0 * f[2] - 6.0 * f[3] + f[4]) / 12.0
    out[-1] = -(-25.0 * g[0] + 48.0 * g[1] - 36.0 * g[2] + 16.0 * g[3] - 3.0 * g[4]) / 12.0
    out[-2] = -(-3.0 * g[0] - 10.0 * g[1] + 18.0 * g[2] - 6.0 * g[3] + g[4]) / 12.0
    return out


@pytest.mark.parametrize('n', [5, 6, 7, 8, 13, 1000])
def test_the_compiled_slopes_are_the_stencils_bit_for_bit(n):
    """The TSA's slopes (dsp.kernels.slope_along) against the stencils in numpy: the same bits,
    and exact on a cubic (a sixth-order stencil inside, fourth order near the ends)."""
    rng = np.random.default_rng(n)
    for scale in (1e-9, 1.0, 1e6):
        y = scale * rng.standard_normal(n)
        assert np.array_equal(index_slope(y), _slope_reference(y))
    i = np.arange(n, dtype=float)
    assert np.allclose(index_slope(0.5 * i ** 3 - i), 1.5 * i ** 2 - 1, rtol=1e-12, atol=1e-9)
