"""Forward sensitivities: the exact derivatives a fit's time domain takes instead of differences.

Checked against central differences of the twin itself (the native runs, whose scales follow
the parameters), in permanent contact where the response is smooth: every kind of parameter
direction (a flank's mean stiffness and a harmonic, the mesh damping, the half backlash, the
static TE, a bearing's stiffness and damping) for the DTE, the encoders' rotation TE and the DTE
rate; the state's bits do not change when sensitivities are carried; a parameter that moves the
mass scale has no direction and is differenced; the restarts of a fit's stretches.
"""

import dataclasses

import numpy as np
import pytest

from gear_dynamics.model.gear_pair import equilibrium
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.sensitivity import equilibrium_tangent, parameter_direction
from gear_dynamics.offline import calibrate as cal
from gear_dynamics.offline.measurement import Measurement
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.events import FollowedEvents, ReplayScript

PHYS = PhysicalParams()
CFG = RealtimeConfig(torque_slew=3000.0, speed_slew=4000.0)
#: 600 N*m: permanent drive-flank contact through a speed ramp and a torque step.
TORQUE = 600.0
EVENTS = [RunEvent(t0_ns=0, sample_index=1000, kind='speed_ramp', value=500.0, samples=3000),
          RunEvent(t0_ns=0, sample_index=5000, kind='torque', value=780.0)]
LAST = 8000
KEYS = ['khm1', 'khr1[0]', 'ch', 'backlash_half', 'e_r[0]', 'K_1x', 'C_2z']


def twin(phys=PHYS):
    v = VirtualGearPair(phys, 380.0, torque=TORQUE, config=CFG)
    v.reset()
    return v


def moved(key, factor, phys=PHYS):
    return cal.with_values(phys, [key], [cal.value_of(phys, key) * factor])


def direction(key, phys=PHYS):
    return parameter_direction(phys, lambda f: moved(key, f, phys))


@pytest.mark.parametrize('quantity', ['dte', 'rotation_te', 'dte_rate'])
def test_sensitivities_are_the_derivatives_of_the_twins_output(quantity):
    """Within 3e-5 of central differences (1e-5 in log p) of the native runs: measured 5e-6 for
    khm1 (whose difference also moves the time scale, and with it the steps) and 1e-10 to 5e-8
    for the others, which is the differences' own accuracy."""
    t_ns, series, phase, slopes = twin().replay_sensitivity(
        EVENTS, LAST, quantity, np.array([direction(k) for k in KEYS]))
    plain = twin().replay_series(EVENTS, LAST, quantity)
    for a, b in zip((t_ns, series, phase), plain):
        np.testing.assert_array_equal(a, b)             # the state's bits are the same
    if quantity == 'dte':
        assert series.min() > PHYS.backlash_half        # in contact throughout
    eps = 1e-5
    fds = []
    for key in KEYS:
        hi = twin(moved(key, np.exp(eps))).replay_series(EVENTS, LAST, quantity)[1]
        lo = twin(moved(key, np.exp(-eps))).replay_series(EVENTS, LAST, quantity)[1]
        fds.append((hi - lo) / (2 * eps))
    largest = max(np.abs(fd).max() for fd in fds)
    for key, slope, fd in zip(KEYS, slopes, fds):
        if quantity == 'dte_rate' and key == 'backlash_half':
            # In contact the backlash moves the DTE by a constant: its rate not at all (the
            # difference is rounding, 1e-10 of the largest slope).
            assert not slope.any() and np.abs(fd).max() < 1e-9 * largest
            continue
        assert np.abs(slope - fd).max() < 3e-5 * np.abs(fd).max(), key


def test_in_contact_the_backlash_moves_the_dte_by_itself():
    """d DTE / d log b = b exactly while the flank stays in contact: the static offset, with
    no dynamics (the load depends on lambda - b only); a coast-flank stiffness, never in mesh
    here, has no sensitivity at all."""
    *_, slopes = twin().replay_sensitivity(EVENTS, LAST, 'dte', np.array(
        [direction('backlash_half'), direction('khm2')]))
    np.testing.assert_allclose(slopes[0], PHYS.backlash_half, rtol=1e-12)
    assert not slopes[1].any()


def test_a_parameter_that_moves_the_mass_scale_has_no_direction():
    """A mass, an inertia or a radius moves m_e (and the dimensionless form): differenced."""
    for key in ('m1', 'I1x', 'rm1'):
        assert direction(key) is None, key
    assert direction('khm1') is not None
    d = direction('ch')
    assert d[[i for i in range(d.size) if d[i]]].size == 3     # zeta_1h, zeta_2h, zeta_h only


@pytest.mark.parametrize('torque', [300.0, -300.0])
def test_the_equilibriums_tangent_is_its_derivative(torque):
    """Against central differences of the static equilibrium in the held scales, both flanks."""
    s = PHYS.scaling
    for key in ('khm1', 'khm2', 'backlash_half', 'K_1x', 'K_2z'):
        d = direction(key)
        exact = equilibrium_tangent(PHYS.to_dimensionless(torque), d, s.f_1m(torque))
        eq = [equilibrium(moved(key, f).to_dimensionless(torque, s)) for f in (1 + 1e-6,
                                                                                1 - 1e-6)]
        fd = (eq[0] - eq[1]) / (np.log1p(1e-6) - np.log1p(-1e-6))
        np.testing.assert_allclose(exact, fd, rtol=1e-7, atol=1e-9 * np.abs(fd).max(),
                                   err_msg=key)


def test_a_cut_script_is_the_same_run_and_restarts_the_sensitivities():
    """Stops end a compiled stretch only (the same bits); at each, the sensitivities start
    again from the static equilibrium's: before it they are unchanged, after it the khm1
    transient carried from the start is gone, the backlash offset is not."""
    script = ReplayScript.of(EVENTS)
    cut = script.cut([500, 1000, 2500, 9000])
    kinds = [type(item).__name__ if not isinstance(item, int) else item for item in cut.items]
    assert kinds == [500, 1000, 'FollowedEvents', 2500, 'FollowedEvents', 9000]
    assert cut.items[2].events == (EVENTS[0],) and cut.items[4].events == (EVENTS[1],)
    whole = twin().replay(script, LAST)
    again = twin().replay(cut, LAST)
    np.testing.assert_array_equal(whole.dte, again.dte)
    np.testing.assert_array_equal(whole.state, again.state)
    dirs = np.array([direction('khm1'), direction('backlash_half')])
    *_, free = twin().replay_sensitivity(script, LAST, 'dte', dirs)
    *_, held = twin().replay_sensitivity(script, LAST, 'dte', dirs, restarts=[6000])
    np.testing.assert_array_equal(free[:, :6000], held[:, :6000])
    assert not np.allclose(free[0, 6000:6100], held[0, 6000:6100], rtol=1e-3)
    np.testing.assert_allclose(held[1], PHYS.backlash_half, rtol=1e-12)


def test_followed_events_split_at_a_sample():
    run = ReplayScript.of(EVENTS).items[0]
    assert isinstance(run, FollowedEvents)
    before, after = run.split(5000)
    assert before.events == (EVENTS[0],) and after.events == (EVENTS[1],)
    none, whole = run.split(0)
    assert none is None and whole.events == run.events
    whole, none = run.split(6000)
    assert none is None and whole.events == run.events


def test_a_fits_jacobian_is_exact_where_the_model_has_directions_and_differenced_elsewhere():
    """Mixed keys: the damping's column from the sensitivities (within 1e-4 of a forward
    difference over 1e-6, the fit's step), the mass's differenced (the same runs as with
    differences throughout); a column the data does not see is exactly zero."""
    t_ns, dte, _ = twin().replay_series(EVENTS, LAST, 'dte')
    meas = Measurement(t_ns[200:-2], dte[200:-2], 'dte')
    problem = cal.problem_for(PHYS, CFG, twin().snapshot(), EVENTS, meas, ['ch', 'm1', 'khm2'],
                              skip=0.0)
    problem = dataclasses.replace(problem, time_points=np.arange(0, meas.t_ns.size, 3))
    x = np.log([cal.value_of(PHYS, k) for k in problem.keys]) + 0.01
    assert problem.exact_columns(x) == [0, 2]
    ev = cal.Evaluator(problem)
    f0 = cal.stage_residual(problem, problem.signal(x), 'time', cal.stage_target(problem, 'time'))
    exact, columns = cal.time_jacobian(problem, x, f0, ev, 1e-6)
    diff, none = cal.time_jacobian(problem, x, f0, ev, 1e-6, exact=False)
    assert columns == [0, 2] and none == []
    assert np.abs(exact[:, 0] - diff[:, 0]).max() < 1e-4 * np.abs(diff[:, 0]).max()
    np.testing.assert_array_equal(exact[:, 1], diff[:, 1])
    assert not exact[:, 2].any()


def test_a_direction_s_forcing_leaves_out_only_what_it_does_not_move(monkeypatch):
    """The tangents skip the parts of the packed model a direction does not move (khm1's
    moves P_K_HM1 alone): the same sensitivities as the whole forcing evaluated, through both
    flanks, the gap between them and a speed ramp; a part it moves is never left out."""
    from gear_dynamics.model import kernels as K
    from gear_dynamics.model import tangent_kernels as TK
    keys = ['khm1', 'khm2', 'khr1[0]', 'khr2[0]', 'ch', 'backlash_half', 'e_r[0]', 'K_1x']
    dirs = np.array([direction(k) for k in keys])
    m = twin().engine.model.arrays
    terms = TK.tangent_work(dirs, m)[TK.WV_ROWS:]
    sparse = {k: [c for c in range(5) if t[c]] for k, t in zip(keys, terms)}
    assert sparse['khm1'] == sparse['khm2'] == [] and sparse['e_r[0]'] == [TK.TERM_TE]
    assert sparse['khr1[0]'] == [TK.TERM_KH1] and sparse['khr2[0]'] == [TK.TERM_KH2]
    assert sparse['ch'] == sparse['backlash_half'] == sparse['K_1x'] == [TK.TERM_COEFFS]
    # Into coast contact and back: the torque through zero twice, the flanks apart between.
    events = [RunEvent(t0_ns=0, sample_index=500, kind='speed_ramp', value=450.0, samples=4000),
              RunEvent(t0_ns=0, sample_index=1000, kind='torque', value=-600.0),
              RunEvent(t0_ns=0, sample_index=7000, kind='torque', value=600.0)]
    last = 12000

    def run():
        return twin().replay_sensitivity(events, last, 'dte', dirs)

    t_ns, dte, _, slopes = run()
    assert dte.min() < -PHYS.backlash_half < PHYS.backlash_half < dte.max()
    real = K.tangent_work

    def whole(dm, model):
        wv = real(dm, model)
        wv[TK.WV_ROWS:] = 1.0                   # every part evaluated
        return wv

    monkeypatch.setattr(K, 'tangent_work', whole)
    t_all, dte_all, _, slopes_all = run()
    np.testing.assert_array_equal(dte, dte_all)
    np.testing.assert_array_equal(slopes, slopes_all)
    assert all(np.abs(s).max() > 0 for s in slopes)
