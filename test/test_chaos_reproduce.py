"""Lyapunov exponents on known answers, the paper's conclusions as properties, Dask, reproduce."""

import json

import numpy as np
import pytest
from test_limits import linear_response_amplitude  # noqa: F401  (the same LTI model)

from gear_dynamics.model.engine import simulate
from gear_dynamics.model.presets import preset
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.study.chaos import CHAOS_THRESHOLD, largest_lyapunov
from gear_dynamics.study.sweep import RunSettings, sweep

GRID = np.round(np.linspace(0.5, 1.5, 41), 6)
QUICK = RunSettings(transient_periods=250, periods=60)


def linear_matrix(p):
    a1, a2, a3 = p.directions
    c = np.array([a1, -a2, -a3, -a1, a2, a3])
    D, S = np.zeros((7, 7)), np.zeros((7, 7))
    zeta = [p.zeta_1x, p.zeta_1y, p.zeta_1z, p.zeta_2x, p.zeta_2y, p.zeta_2z]
    kb = [p.k_1x, p.k_1y, p.k_1z, p.k_2x, p.k_2y, p.k_2z]
    for i in range(6):
        zh, kh = (p.zeta_1h, p.k_1h) if i < 3 else (p.zeta_2h, p.k_2h)
        D[i, i], S[i, i] = 2 * zeta[i], kb[i]
        D[i, 6], S[i, 6] = -c[i] * 2 * zh, -c[i] * kh * p.k_hm1
    D[6, 6], S[6, 6] = 2 * a3**2 * p.zeta_h, a3**2 * p.k_hm1
    D[6, :] -= c @ D[:6, :]
    S[6, :] -= c @ S[:6, :]
    return np.block([[np.zeros((7, 7)), np.eye(7)], [-S, -D]])


def test_lyapunov_of_a_damped_linear_case_is_its_slowest_decay_rate():
    p = preset('paper-heavy').replace(k_hr1=(), k_hr2=(), F_e=(0.02,), f_1m=1.5)
    exact = np.linalg.eigvals(linear_matrix(p)).real.max()
    r = simulate(p, 0.9, transient_periods=300, periods=1)
    assert r.summary.regime == Regime.NONE
    est = largest_lyapunov(p, 0.9, r.final, periods=400, align_periods=200)
    assert exact < 0 and est < 0
    # Slow alignment: the bearing modes decay at nearly the same rate (-0.0100 vs -0.0097).
    assert est == pytest.approx(exact, rel=0.05)


def test_lyapunov_is_positive_in_a_chaotic_band_and_negative_on_a_periodic_orbit():
    p = preset('paper-light').replace(k_hm1=2.0)
    chaotic = simulate(p, 0.62, transient_periods=300, periods=64)
    assert chaotic.summary.period == 0                      # no period up to 16 either
    assert largest_lyapunov(p, 0.62, chaotic.final) > 10 * CHAOS_THRESHOLD
    periodic = simulate(p, 1.0, transient_periods=300, periods=64)
    assert periodic.summary.period == 1
    assert largest_lyapunov(p, 1.0, periodic.final) < 0


def test_conclusion_1_coast_stiffness_only_changes_double_sided_points():
    """Every steady state that is not double-sided is a steady state, bit for bit, for any k_hm2.

    (Point by point from rest the claim can fail: a transient that touches the coast flank may
    settle on another of the coexisting attractors.)"""
    soft, stiff = (preset('paper-light').replace(k_hm1=2.0, k_hm2=k) for k in (0.5, 2.0))
    same = changed = 0
    for w in GRID:
        settled = simulate(soft, w, transient_periods=250, periods=1).final
        a = simulate(soft, w, transient_periods=0, periods=60, state=settled).summary
        b = simulate(stiff, w, transient_periods=0, periods=60, state=settled).summary
        if a.regime != Regime.DOUBLE:
            assert a.A == b.A and a.regime == b.regime
            same += 1
        elif a.A != b.A:
            changed += 1
    assert same > 10 and changed > 3


def test_conclusion_2_drive_stiffness_changes_the_response_everywhere():
    a, b = (sweep(preset('paper-light').replace(k_hm1=k), GRID, continuation=False,
                  settings=QUICK) for k in (1.0, 2.0))
    rel = np.array([abs(x.state.A - y.state.A) / max(x.state.A, y.state.A)
                    for x, y in zip(a, b)])
    assert np.mean(rel > 0.01) > 0.9


def test_conclusion_3_heavy_load_has_fewer_double_sided_points():
    def doubles(name):
        return sum(p.state.regime == Regime.DOUBLE
                   for k in (0.5, 1.0, 1.5, 2.0)
                   for p in sweep(preset(name).replace(k_hm1=k), GRID, settings=QUICK))
    light, heavy = doubles('paper-light'), doubles('paper-heavy')
    assert heavy < light, (heavy, light)


def test_conclusion_4_light_load_is_more_chaotic_at_the_stiffer_drive_flank():
    s = RunSettings(transient_periods=250, periods=40, lyapunov=True)

    def chaotic(k):
        pts = sweep(preset('paper-light').replace(k_hm1=k), GRID, settings=s)
        return sum(p.state.lyapunov > CHAOS_THRESHOLD for p in pts)
    assert chaotic(2.0) > chaotic(1.0)


def test_dask_local_cluster_gives_the_same_sweep_as_the_local_pool():
    distributed = pytest.importorskip('distributed')
    p = preset('paper-light').replace(k_hm1=2.0)
    omegas = np.round(np.linspace(1.1, 1.25, 6), 6)
    local = sweep(p, omegas, direction='both', settings=QUICK, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host='127.0.0.1',
                                  dashboard_address=':0', processes=True) as cluster, \
            distributed.Client(cluster) as client:
        remote = sweep(p, omegas, direction='both', settings=QUICK, executor=client)
        indep = sweep(p, omegas, continuation=False, settings=QUICK, executor=client)
    assert [(q.direction, q.state.omega_h, q.state.A) for q in remote] == \
        [(q.direction, q.state.omega_h, q.state.A) for q in local]
    assert [q.state.A for q in indep] == [q.state.A for q in sweep(
        p, omegas, continuation=False, settings=QUICK, workers=1)]


@pytest.mark.slow
def test_reproduce_writes_every_figure(tmp_path, capsys):
    from gear_dynamics.cli import main
    assert main(['reproduce', '--out', str(tmp_path), '--transient-periods', '100',
                 '--periods', '30', '--no-progress']) == 0
    for n in range(2, 8):
        assert (tmp_path / f'figure{n}.png').stat().st_size > 30000
        d = json.loads((tmp_path / f'figure{n}.json').read_text())
        assert len(d['panels']) in (2, 4)
    assert '| 4 | all | chaos |' in capsys.readouterr().out


def test_map_command(tmp_path, capsys):
    from gear_dynamics.cli import main
    assert main(['map', '--values', '1:2:0.5', '--omega-h', '0.9:1.1:0.1', '--periods', '20',
                 '--transient-periods', '50', '--plot', str(tmp_path / 'm.png'), '--out',
                 str(tmp_path / 'm.npz'), '--no-progress']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['points'] == 9
    m = np.load(tmp_path / 'm.npz')
    assert m['regime'].shape == (3, 3) and (tmp_path / 'm.png').stat().st_size > 10000
