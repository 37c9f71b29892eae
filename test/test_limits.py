"""Exact limits of the model: the linear frequency response, rigid bearings, flank invariance."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_dynamics.model.engine import simulate
from gear_dynamics.model.steady_state import Regime


def linear_response_amplitude(p, omega):
    """Steady-state |lambda| amplitude of the LTI system (2.9) on the drive flank, k_hr = 0.

    q'' + D q' + S q = E fe with fe = F_e omega^2 cos(omega tau), built from MODEL.md's
    equations here (not from the package's kernels), and solved as a complex frequency response.
    """
    a1, a2, a3 = p.directions
    c = np.array([a1, -a2, -a3, -a1, a2, a3])      # lambda'' contains -c . bearing accelerations
    zeta = np.array([p.zeta_1x, p.zeta_1y, p.zeta_1z, p.zeta_2x, p.zeta_2y, p.zeta_2z])
    kb = np.array([p.k_1x, p.k_1y, p.k_1z, p.k_2x, p.k_2y, p.k_2z])
    zh = np.array([p.zeta_1h] * 3 + [p.zeta_2h] * 3)
    kh = np.array([p.k_1h] * 3 + [p.k_2h] * 3)
    D = np.zeros((7, 7))
    S = np.zeros((7, 7))
    for i in range(6):
        D[i, i] = 2 * zeta[i]
        S[i, i] = kb[i]
        D[i, 6] = -c[i] * 2 * zh[i]                 # bearing i sees +c_i (2 zeta_ih lambda' + ...)
        S[i, 6] = -c[i] * kh[i] * p.k_hm1
    # lambda'' = fe - 2 a3^2 zeta_h lambda' - a3^2 k lambda - c . (bearing accelerations)
    D[6, 6] = 2 * a3**2 * p.zeta_h
    S[6, 6] = a3**2 * p.k_hm1
    D[6, :] -= c @ D[:6, :]
    S[6, :] -= c @ S[:6, :]
    E = np.zeros(7)
    E[6] = 1.0
    Q = np.linalg.solve(S - omega**2 * np.eye(7) + 1j * omega * D, E * p.F_e[0] * omega**2)
    return abs(Q[6])


@pytest.mark.parametrize('omega_h', [0.6, 0.95, 1.3])
def test_linear_regime_matches_the_analytic_frequency_response(heavy, omega_h):
    p = heavy.replace(k_hr1=(), k_hr2=(), F_e=(0.02,), f_1m=1.5)
    expected = 2 * linear_response_amplitude(p, omega_h)
    errors = []
    for n in (32, 64, 128):
        r = simulate(p, omega_h, transient_periods=600, periods=50, steps_per_period=n).summary
        assert r.regime == Regime.NONE               # no contact loss: the system is linear
        errors.append(abs(r.A / expected - 1))
    assert errors[-1] < 1e-5
    # RK4's fourth order: each halving of the step divides the error by ~16.
    assert errors[0] / errors[1] > 12 and errors[1] / errors[2] > 12


def rigid_bearing_amplitude(p, omega_h, transient=300, periods=60):
    """The single lambda equation of the rigid-bearing limit (MODEL.md), integrated here."""
    a1, a2, a3 = p.directions
    b = p.b

    def f(t, y):
        lam, v = y
        phase = omega_h * t
        if lam > b:
            P = (p.k_hm1 + p.k_hr1[0] * math.cos(phase)) * (lam - b)
        elif lam < -b:
            P = (p.k_hm2 + p.k_hr2[0] * math.cos(phase)) * (lam + b)
        else:
            P = 0.0
        fe = p.F_e[0] * omega_h**2 * math.cos(phase)
        return [v, a3 * p.f_1m + fe - 2 * a3**2 * p.zeta_h * v - a3**2 * P]

    T = 2 * math.pi / omega_h
    lam0 = b + p.f_1m / (a3 * p.k_hm1)
    sol = solve_ivp(f, (0, (transient + periods) * T), [lam0, 0.0], method='DOP853', rtol=1e-10,
                    atol=1e-12, max_step=T / 64, dense_output=True)
    t = np.linspace(transient * T, (transient + periods) * T, periods * 2048)
    lam = sol.sol(t)[0]
    return lam.max() - lam.min()


def test_stiff_bearings_approach_the_rigid_bearing_equation(light):
    omega_h = 0.7
    rigid = rigid_bearing_amplitude(light, omega_h)
    errors = []
    for k in (10.0, 1e3):
        p = light.replace(k_ij=k)
        # The bearing modes at sqrt(k) need a finer step for RK4 stability.
        n = max(32, int(8 * math.sqrt(k) / omega_h))
        A = simulate(p, omega_h, steps_per_period=n, periods=60).summary.A
        errors.append(abs(A - rigid) / rigid)
    assert errors[1] < errors[0]
    assert errors[1] < 5e-3, errors


def test_coast_stiffness_cannot_matter_without_back_contact(light):
    """lambda never goes below -b: every output for two k_hm2 is identical, bit for bit."""
    runs = [simulate(light.replace(k_hm2=k), 1.2, record=True) for k in (0.5, 2.0)]
    assert runs[0].summary.regime == Regime.SINGLE
    assert runs[0].summary.lambda_min > -light.b
    assert runs[0].summary.A == runs[1].summary.A
    np.testing.assert_array_equal(runs[0].trace, runs[1].trace)


def test_coast_stiffness_matters_with_back_contact(light):
    runs = [simulate(light.replace(k_hm1=2.0, k_hm2=k), 0.5) for k in (0.5, 2.0)]
    assert runs[0].summary.regime == Regime.DOUBLE
    assert runs[0].summary.A != pytest.approx(runs[1].summary.A, rel=1e-3)


def test_a_vanishing_flank_stiffness_at_no_torque_is_no_runaway():
    """The runaway limit is b + the static deflection under the load + the TE: with no load
    the deflection adds nothing, however soft the flank (found by the node's fuzz test)."""
    from gear_dynamics.model.params import PhysicalParams
    from gear_dynamics.realtime import VirtualGearPair
    p = PhysicalParams().replace(khm1=1e-300, khr1=(0.0,))
    v = VirtualGearPair(p, 300.0, torque=0.0)
    b = v.advance_to_index(400, catch_up=False)
    assert b.index.size == 400 and v.health.resets == 0
