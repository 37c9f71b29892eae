"""The reduction (2.9) against the paper's dimensional 8-DOF equations (2.5), in SI units.

The 8-DOF model keeps both rotations (theta_1x, theta_2y) and is written here from MODEL.md's
'Dimensional equations' alone, with none of the package's kernels: if the reduction, the scaling
or a sign were wrong, lambda_n / b would not follow the reduced model's lambda.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_dynamics.model.engine import Engine, EngineState
from gear_dynamics.model.gear_pair import rotation_te
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.presets import preset


def eight_dof_rhs(phys: PhysicalParams, T1: float, omega_mesh: float):
    a1, a2, a3 = phys.geometry.directions
    b = phys.backlash_half
    T2 = T1 * phys.rm2 / phys.rm1
    K1 = np.array([phys.K_1x, phys.K_1y, phys.K_1z])
    K2 = np.array([phys.K_2x, phys.K_2y, phys.K_2z])
    C1 = np.array([phys.C_1x, phys.C_1y, phys.C_1z])
    C2 = np.array([phys.C_2x, phys.C_2y, phys.C_2z])

    def te(t):
        e = sum(a * math.cos(r * omega_mesh * t + ph)
                for r, (a, ph) in enumerate(zip(phys.e_r, phys.phi_e), 1))
        de = sum(-a * r * omega_mesh * math.sin(r * omega_mesh * t + ph)
                 for r, (a, ph) in enumerate(zip(phys.e_r, phys.phi_e), 1))
        return e, de

    def kh(t, lam):
        if lam > b:
            return phys.khm1 + sum(a * math.cos(r * omega_mesh * t + ph) for r, (a, ph)
                                   in enumerate(zip(phys.khr1, phys.phi_hr1), 1))
        if lam < -b:
            return phys.khm2 + sum(a * math.cos(r * omega_mesh * t + ph) for r, (a, ph)
                                   in enumerate(zip(phys.khr2, phys.phi_hr2), 1))
        return 0.0

    def f(t, s):
        X1, Y1, Z1, th1, X2, Y2, Z2, th2 = s[:8]
        V = s[8:]
        e, de = te(t)
        lam = (a1 * (X2 - X1) + a2 * (Y1 - Y2)
               + a3 * (Z1 - Z2 + phys.rm1 * th1 - phys.rm2 * th2) - e)
        dlam = (a1 * (V[4] - V[0]) + a2 * (V[1] - V[5])
                + a3 * (V[2] - V[6] + phys.rm1 * V[3] - phys.rm2 * V[7]) - de)
        fb = lam - b if lam > b else lam + b if lam < -b else 0.0
        Fn = kh(t, lam) * fb + phys.ch * dlam
        Fx, Fy, Fz = a1 * Fn, -a2 * Fn, -a3 * Fn
        acc = np.empty(8)
        acc[0:3] = (np.array([Fx, Fy, Fz]) - C1 * V[0:3] - K1 * s[0:3]) / phys.m1
        acc[3] = (T1 + Fz * phys.rm1) / phys.I1x
        acc[4:7] = (-np.array([Fx, Fy, Fz]) - C2 * V[4:7] - K2 * s[4:7]) / phys.m2
        acc[7] = (-T2 - Fz * phys.rm2) / phys.I2y
        return np.concatenate([V, acc])

    def lam_of(s, t):
        e, _ = te(t)
        return (a1 * (s[4] - s[0]) + a2 * (s[1] - s[5])
                + a3 * (s[2] - s[6] + phys.rm1 * s[3] - phys.rm2 * s[7]) - e)

    return f, lam_of


CASES = [
    ('single-sided, MODEL.md physical set', {}, 1.2),
    ('double-sided, stiff drive flank', {'k_hm1': 2.0}, 0.5),
    ('coast-flank load, two TE harmonics', {'f_1m': -0.5, 'F_e': (0.5, 0.1), 'k_hr2': (0.2, 0.1)},
     0.8),
]


def _both_models(overrides, omega_h):
    """The reduced model's trace rows and the 8-DOF solution from the same start, in SI."""
    d = preset('paper-light').replace(**overrides)
    phys = PhysicalParams.from_dimensionless(d, omega_n=14142.135623730951)
    assert phys.scaling.omega_n == pytest.approx(14142.135623730951)
    wn, b = phys.scaling.omega_n, phys.backlash_half
    omega_mesh = omega_h * wn
    periods, n_per = 25, 256

    # Reduced model from equilibrium, fine fixed step.
    state = EngineState.at_rest(d, omega_h)
    h = 2 * math.pi / (omega_h * n_per)
    rows = Engine(d).advance(state, h, periods * n_per, stride=8)

    # The same initial configuration in SI, rotations chosen so that lambda_n = b lambda.
    y0 = state.at_rest(d, omega_h).y
    a1, a2, a3 = phys.geometry.directions
    X = y0[:6] * b
    e0 = sum(a * math.cos(ph) for a, ph in zip(phys.e_r, phys.phi_e))
    th1 = (b * y0[6] + e0 - a1 * (X[3] - X[0]) - a2 * (X[1] - X[4]) - a3 * (X[2] - X[5])) / (
        a3 * phys.rm1)
    s0 = np.zeros(16)
    s0[[0, 1, 2, 4, 5, 6]] = X
    s0[3] = th1
    f, lam_of = eight_dof_rhs(phys, phys.scaling.torque(d.f_1m), omega_mesh)
    assert lam_of(s0, 0.0) / b == pytest.approx(y0[6], rel=1e-12)
    t = rows[:, 0] / wn
    sol = solve_ivp(f, (0, t[-1]), s0, method='DOP853', t_eval=t, rtol=1e-10, atol=1e-16,
                    max_step=2 * math.pi / omega_mesh / 64)
    assert sol.success
    return d, phys, rows, sol, f, lam_of


@pytest.mark.parametrize('label,overrides,omega_h', CASES)
def test_reduced_model_follows_the_8dof_equations(label, overrides, omega_h):
    d, phys, rows, sol, _, lam_of = _both_models(overrides, omega_h)
    b = phys.backlash_half
    lam_reduced = rows[:, 2 + 6]
    lam_8dof = np.array([lam_of(sol.y[:, i], ti) for i, ti in enumerate(sol.t)]) / b
    A = lam_reduced.max() - lam_reduced.min()
    err = np.abs(lam_8dof - lam_reduced).max()
    assert A > 1.0, label  # the case really impacts
    assert err < 2e-5 * A, (label, err)
    # What two encoders measure, rm1 theta_1x - rm2 theta_2y, recovered from the reduced states.
    rot_8dof = (phys.rm1 * sol.y[3] - phys.rm2 * sol.y[7]) / b
    rot_reduced = rotation_te(rows[:, 2:9], rows[:, 1], d)
    assert np.ptp(rot_8dof) > 0.5 * A, label       # the rotations carry most of the motion
    assert np.abs(rot_8dof - rot_reduced).max() < 2e-5 * A, label


@pytest.mark.parametrize('label,overrides,omega_h', CASES)
def test_bearing_forces_and_body_accelerations_follow_the_8dof_equations(label, overrides,
                                                                         omega_h):
    """F = K X + C dX/dt of each bearing and the bodies' accelerations, from the reduced
    states (``PhysicalParams.bearing_forces``, ``body_accelerations``), against the 8-DOF
    solution's and its right-hand side's, sample by sample, through impacts."""
    d, phys, rows, sol, f, _ = _both_models(overrides, omega_h)
    s = phys.scaling
    y = rows[:, 2:16]
    bearing = phys.bearing_forces(y)
    force = s.k_hm * s.length * (rows[:, 16] + 2.0 * d.zeta_h * y[:, 13])
    accel = phys.body_accelerations(bearing, force)
    K = np.array([phys.K_1x, phys.K_1y, phys.K_1z, phys.K_2x, phys.K_2y, phys.K_2z])
    C = np.array([phys.C_1x, phys.C_1y, phys.C_1z, phys.C_2x, phys.C_2y, phys.C_2z])
    xyz = [0, 1, 2, 4, 5, 6]
    want_bearing = (K * sol.y[xyz].T + C * sol.y[[8 + i for i in xyz]].T)
    want_accel = np.array([f(ti, sol.y[:, i])[[8 + j for j in xyz]]
                           for i, ti in enumerate(sol.t)])
    scale_f = np.abs(want_bearing).max(axis=0)
    scale_a = np.abs(want_accel).max(axis=0)
    # As lambda_n itself (2e-5 of A): away from the instants of a flank switch, where the
    # acceleration jumps and a sample a hair either side of it differs by the jump.
    lam = y[:, 6]
    b = 1.0
    flank = np.sign(lam) * (np.abs(lam) > b)
    steady = np.ones(lam.size, bool)
    steady[1:] &= flank[1:] == flank[:-1]
    steady[:-1] &= flank[1:] == flank[:-1]
    assert (~steady).any() or label.startswith('single'), label      # impacts in the cases
    assert np.all(np.abs(bearing - want_bearing).max(axis=0) <= 2e-5 * scale_f), label
    err = np.abs(accel - want_accel)[steady].max(axis=0)
    assert np.all(err <= 2e-5 * scale_a), (label, err / scale_a)
