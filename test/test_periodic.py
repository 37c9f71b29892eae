"""Periodic orbits: shooting, Floquet multipliers, continuation, branch switching, basins."""

import json
import math

import numpy as np
import pytest
from scipy.linalg import expm

from gear_dynamics.cli import main as cli
from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import EngineState, simulate, simulate_reference
from gear_dynamics.model.gear_pair import MeshPhase, PackedModel
from gear_dynamics.model.presets import preset
from gear_dynamics.study.basins import basins, run_row
from gear_dynamics.study.periodic import branch_family, flow, NoConvergence, shoot

LIGHT = preset('paper-light')
# A periodic double-sided response: a lighter load, period 2 (found by a brute-force scan).
RATTLE = (LIGHT.replace(f_1m=0.1), 0.75, 2)


def _close_sets(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    """Largest distance from a member of either set to the nearest of the other."""
    d = np.abs(a[:, None] - b[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def test_vector_field_is_continuous_at_the_flank_boundaries():
    """Why no saltation matrix: both regions' formulas agree on |lambda| = b."""
    model = PackedModel.from_params(LIGHT)
    rng = np.random.default_rng(3)
    for level, regions in ((LIGHT.b, (1, 0)), (-LIGHT.b, (0, -1))):
        for _ in range(5):
            y = rng.normal(size=14)
            y[K.Y_LAMBDA] = level
            phase = float(rng.uniform(0, 2 * np.pi))
            a, _ = model.rhs(0.3, y, phase, 1.1, regions[0])
            b, _ = model.rhs(0.3, y, phase, 1.1, regions[1])
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize('omega_h', [0.9, 1.2])
def test_monodromy_from_the_variational_equations_is_the_derivative_of_the_flow(omega_h):
    orbit = shoot(LIGHT, omega_h)
    model = PackedModel.from_params(LIGHT)
    M = flow(model, orbit.y0, omega_h)[1]
    fd = np.empty((14, 14))
    for j in range(14):
        d = np.zeros(14)
        d[j] = 1e-6
        fd[:, j] = (flow(model, orbit.y0 + d, omega_h, jacobian=False)[0]
                    - flow(model, orbit.y0 - d, omega_h, jacobian=False)[0]) / 2e-6
    assert np.abs(M - fd).max() < 1e-6 * max(1.0, np.abs(M).max())


def test_linear_case_multipliers_are_the_exponentials_of_the_lti_eigenvalues():
    """No harmonics and no contact loss: the system is LTI, M = expm(A T)."""
    p = preset('paper-heavy').replace(k_hr1=(), k_hr2=(), F_e=(0.05,))
    omega_h = 0.6
    orbit = shoot(p, omega_h, steps_per_period=2048)
    assert orbit.converged and orbit.regime.label == 'none'
    model = PackedModel.from_params(p)
    zero, _ = model.rhs(0.0, np.zeros(14), 0.0, omega_h, 1)
    A = np.empty((14, 14))
    for j in range(14):
        e = np.zeros(14)
        e[j] = 1.0
        A[:, j] = model.rhs(0.0, e, 0.0, omega_h, 1)[0] - zero
    expected = np.linalg.eigvals(expm(A * 2 * np.pi / omega_h))
    assert _close_sets(orbit.multipliers, expected, 1e-8) < 1e-8
    assert orbit.stable


def _reference_flow(params, omega_h, y0, periods):
    clock = [0.0, 0.0, omega_h, float(MeshPhase.of(y0[K.Y_LAMBDA], params.b))]
    return simulate_reference(params, omega_h, transient_periods=0, periods=periods,
                              state=EngineState(np.array(y0, float), np.array(clock)),
                              rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize('case', ['none', 'single', 'double'])
def test_orbit_and_multipliers_match_the_adaptive_reference(case):
    params, omega_h, n = {'none': (LIGHT, 0.9, 1), 'single': (LIGHT, 1.2, 1),
                          'double': RATTLE}[case]
    orbit = shoot(params, omega_h, period_n=n, steps_per_period=1024)
    assert orbit.regime.label == case
    ref = _reference_flow(params, omega_h, orbit.y0, n)
    assert np.abs(ref.final.y - orbit.y0).max() < 1e-6          # periodic for the reference too
    assert abs(ref.summary.A - orbit.A) <= 1e-5 * orbit.A
    d = 1e-5
    fd = np.empty((14, 14))
    for j in range(14):
        e = np.zeros(14)
        e[j] = d
        fd[:, j] = (_reference_flow(params, omega_h, orbit.y0 + e, n).final.y
                    - _reference_flow(params, omega_h, orbit.y0 - e, n).final.y) / (2 * d)
    assert _close_sets(orbit.multipliers, np.linalg.eigvals(fd), 1e-5) < 1e-5


def _down_and_up_sweeps(params, omegas):
    """Brute-force continuation sweeps keeping every final state (at mesh phase 0)."""
    out = []
    for order in (omegas, omegas[::-1]):
        state = None
        for w in order:
            r = simulate(params, float(w), transient_periods=300, periods=100, state=state)
            state = r.final
            out.append((float(w), r.summary, state.y.copy()))
    return out


@pytest.fixture(scope='module')
def light_branches():
    family = branch_family(LIGHT, 0.5, 1.5, steps_per_period=24, ds_max=0.02)
    return family[0], family[1:]


def _on_branch(branch, omega_h, orbit):
    """Does Newton from the branch, interpolated at omega_h, land on this orbit?"""
    pts = branch.points
    for p, q in zip(pts, pts[1:]):
        lo, hi = sorted((p.value, q.value))
        if not lo <= omega_h <= hi or hi == lo:
            continue
        s = (omega_h - p.value) / (q.value - p.value)
        guess = (1 - s) * p.y0 + s * q.y0
        try:
            o = shoot(PackedModel.from_params(LIGHT), omega_h, guess, period_n=orbit.period_n,
                      steps_per_period=24)
        except NoConvergence:
            continue
        if np.abs(o.y0 - orbit.y0).max() < 1e-7:
            return o
    return None


def test_brute_force_sweeps_lie_on_the_continued_branches(light_branches):
    branch, doubled = light_branches
    assert len(branch.points) >= 40 and len(doubled) >= 1
    omegas = np.round(np.arange(0.8, 1.3001, 0.02), 6)
    checked = 0
    for w, s, y in _down_and_up_sweeps(LIGHT, omegas):
        if s.period not in (1, 2):
            continue
        orbit = shoot(LIGHT, w, y, period_n=s.period, steps_per_period=24)
        assert abs(orbit.A - s.A) <= 1e-5 * s.A, (w, orbit.A, s.A)
        hit = next((o for br in [branch, *doubled] if br.points[0].period_n == s.period
                    for o in [_on_branch(br, w, orbit)] if o is not None), None)
        assert hit is not None, f'the sweep point at omega_h = {w} is on no continued branch'
        assert hit.stable, w
        checked += 1
    assert checked >= 40


def test_every_sweep_jump_sits_at_a_fold_or_bifurcation(light_branches):
    branch, doubled = light_branches
    # Between 0.9 and 1.3 the sweeps stay on the period-1 branch and the period-2 branch born
    # on it (below 0.85 they also visit period-3 and non-periodic responses of other families).
    step = 0.01
    omegas = np.round(np.arange(0.9, 1.3001, step), 6)
    marks = [b.value for br in [branch, *doubled] for b in br.bifurcations
             if b.kind != 'grazing']
    sweeps = _down_and_up_sweeps(LIGHT, omegas)
    half = len(omegas)
    jumps = []
    for run in (sweeps[:half], sweeps[half:]):
        for (w0, s0, _), (w1, s1, _) in zip(run, run[1:]):
            if s0.period != s1.period or abs(s1.A - s0.A) > 0.25:    # A in b
                jumps.append((w0, w1))
    assert len(jumps) >= 2                            # the hysteresis band's two ends
    for w0, w1 in jumps:
        assert any(min(w0, w1) - step <= m <= max(w0, w1) + step for m in marks), (w0, w1)
    # The hysteresis band of the period-1 response is bounded by two folds.
    folds = sorted(b.value for b in branch.bifurcations if b.kind == 'fold' and b.value > 1.0)
    assert len(folds) >= 2 and folds[0] < folds[-1]
    up_jump = next(w1 for w0, w1 in jumps if w1 > w0 and w0 > 1.1)
    assert abs(up_jump - folds[-1]) <= step


def test_period_doubling_branch_matches_a_brute_force_period_two_point(light_branches):
    _, doubled = light_branches
    # Down the sweep from 1.2, the response is period 2 at 1.10 (it came off the fold there).
    state = None
    for w in np.round(np.arange(1.2, 1.0999, -0.01), 6):
        r = simulate(LIGHT, float(w), transient_periods=300, periods=100, state=state)
        state = r.final
    assert r.summary.period == 2
    orbit = shoot(LIGHT, 1.1, state.y, period_n=2, steps_per_period=24)
    assert any(_on_branch(br, 1.1, orbit) is not None for br in doubled)


def test_basin_labels_agree_with_long_brute_force_runs():
    omega_h = 1.13                                  # inside the hysteresis band
    result = basins(LIGHT, omega_h, grid=(6, 6), ranges=((-2.0, 4.0), (-3.0, 3.0)),
                    workers=1)
    labels = result['labels']
    assert len(result['attractors']) >= 2                   # the attractors coexist here
    assert abs(sum(result['fractions']) + result['not_periodic_fraction'] - 1.0) < 1e-12
    assert abs(sum(result['regime_fractions'].values()) - 1.0) < 1e-12
    a_values, b_values = result['axes']
    for i, j in ((0, 0), (2, 3), (5, 5), (3, 1)):
        long = run_row(LIGHT, omega_h, (K.Y_LAMBDA, K.Y_LAMBDA_DOT), a_values[i],
                       [b_values[j]], 1500, 64, 24)[0]
        a = result['attractors'][labels[i, j]]
        assert long.period == a['period']
        assert np.abs(np.subtract(long.cycle, a['cycle'])).max() < 1e-6


def test_periodic_command_prints_the_orbit(capsys):
    assert cli(['periodic', '--omega-h', '1.2', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {'omega_h', 'converged', 'A', 'lambda_min', 'lambda_max', 'regime',
                        'period_n', 'multipliers', 'stable', 'iterations', 'residual'}
    assert out['converged'] and out['stable'] and out['regime'] == 'single'
    assert len(out['multipliers']) == 14 and all(len(m) == 2 for m in out['multipliers'])
    assert math.isclose(out['A'], shoot(LIGHT, 1.2).A, rel_tol=1e-12)


def test_periodic_command_says_when_newton_does_not_converge(capsys):
    params, omega_h = LIGHT.replace(f_1m=0.1), 0.7       # not periodic (brute force)
    assert simulate(params, omega_h, transient_periods=300, periods=64).summary.period == 0
    assert cli(['periodic', '--omega-h', '0.7', '--set', 'f_1m=0.1', '--period-n', '1',
                '--max-iter', '5']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'did not converge' in err[0] and 'Traceback' not in err[0]


def test_continue_command_writes_csv_plot_and_json(tmp_path, capsys):
    csv_path, png = tmp_path / 'b.csv', tmp_path / 'b.png'
    assert cli(['continue', '--omega-h', '1.2:1.1', '--steps-per-period', '24', '--json',
                '--out', str(csv_path), '--plot', str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    kinds = [b['kind'] for b in out['branches'][0]['bifurcations']]
    assert kinds.count('fold') >= 2
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 1 + len(out['branches'][0]['points'])
    assert png.stat().st_size > 10_000


def test_basins_command(tmp_path, capsys):
    png = tmp_path / 'basins.png'
    assert cli(['basins', '--omega-h', '1.13', '--grid', '4x3', '--workers', '2', '--json',
                '--plot', str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert np.array(out['labels']).shape == (4, 3)
    assert png.stat().st_size > 5_000
    assert cli(['basins', '--omega-h', '1.13', '--grid', '4by3']) == 2


def test_continuation_in_a_parameter_key_follows_the_orbits_it_passes():
    """Continuing in k_hm1 at fixed omega_h: each point is the orbit shooting finds there."""
    from gear_dynamics.study.periodic import continue_branch
    branch = continue_branch(LIGHT, 1.0, 1.5, key='k_hm1', omega_h=1.2, steps_per_period=24)
    assert branch.key == 'k_hm1' and len(branch.points) >= 10
    values = [p.value for p in branch.points]
    assert min(values) <= 1.0 + 1e-12 and max(values) >= 1.5
    for p in branch.points[::5]:
        direct = shoot(LIGHT.replace(k_hm1=p.value), 1.2, p.y0, steps_per_period=24)
        assert abs(direct.A - p.A) <= 1e-9 * p.A and np.abs(direct.y0 - p.y0).max() < 1e-8
    assert all(r['k_hm1'] == p.value for r, p in zip(branch.rows(), branch.points))


def test_a_faulty_pair_repeats_over_the_revolution_of_its_faulty_member():
    from gear_dynamics.model.faults import MemberFaults, model_period, ToothFaults
    from gear_dynamics.model.params import DimensionlessParams
    from gear_dynamics.model.validation import ParameterError
    cracked = ToothFaults(pinion=MemberFaults(tooth=7, stiffness_loss=0.3))
    p = DimensionlessParams(faults=cracked)
    orbit = shoot(p, 0.9, period_n=None)
    assert orbit.period_n == 36 and orbit.stable and orbit.residual < 1e-10
    brute = simulate(p, 0.9, transient_periods=36 * 40, periods=36 * 5).summary
    assert orbit.A == pytest.approx(brute.A, rel=1e-3)
    # A sweep's window is whole revolutions of the pinion, sampled once a revolution.
    swept = simulate(p, 0.9, transient_periods=36 * 40, periods=100).summary
    assert swept.period == 36 and swept.poincare.size == 4
    with pytest.raises(ParameterError, match='a multiple of 36 mesh periods'):
        shoot(p, 0.9, period_n=1)
    both = ToothFaults(pinion=cracked.pinion, gear=MemberFaults(runout=0.01))
    assert model_period(both, 36, 40) == 360 and model_period(ToothFaults(), 36, 40) == 1
