import numpy as np
import pytest

from gear_dynamics.model.gear_pair import (
    backlash,
    equilibrium,
    mesh_load,
    mesh_stiffness,
    MeshPhase,
    PackedModel,
    static_te,
)


def test_backlash_function():
    lam = np.array([-3.0, -1.0, -0.5, 0.0, 0.999, 1.0, 1.5])
    assert backlash(lam, 1.0).tolist() == [-2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]


def test_mesh_phase_of():
    assert MeshPhase.of(1.01, 1.0) is MeshPhase.DRIVE
    assert MeshPhase.of(1.0, 1.0) is MeshPhase.SEPARATED
    assert MeshPhase.of(-1.2, 1.0) is MeshPhase.COAST


def test_flank_stiffness_series(light):
    p = light.replace(k_hm1=1.5, k_hr1=(0.2, 0.1), phi_hr1=(0.0, 0.5), k_hm2=0.7, k_hr2=(0.0,))
    phi = np.linspace(0, 4 * np.pi, 17)
    want = 1.5 + 0.2 * np.cos(phi) + 0.1 * np.cos(2 * phi + 0.5)
    np.testing.assert_allclose(mesh_stiffness(phi, p, MeshPhase.DRIVE), want)
    np.testing.assert_allclose(mesh_stiffness(phi, p, MeshPhase.COAST), 0.7)
    np.testing.assert_allclose(mesh_stiffness(phi, p, MeshPhase.SEPARATED), 0.0)
    # P uses the drive flank above b, the coast flank below -b, nothing in between.
    assert mesh_load(2.0, 0.0, p) == pytest.approx(1.5 + 0.2 + 0.1 * np.cos(0.5))
    assert mesh_load(-3.0, 0.0, p) == pytest.approx(0.7 * -2.0)
    assert mesh_load(0.3, 0.0, p) == 0.0
    np.testing.assert_allclose(static_te(phi, p), 0.5 * np.cos(phi))


@pytest.mark.parametrize('f_1m', [0.25, 1.0, -0.6])
def test_equilibrium_is_a_rest_state(light, f_1m):
    """With no excitation, MODEL.md's static equilibrium has zero acceleration."""
    p = light.replace(F_e=(), k_hr1=(), k_hr2=(), f_1m=f_1m)
    y = equilibrium(p)
    region = MeshPhase.of(y[6], p.b)
    assert region == (MeshPhase.DRIVE if f_1m > 0 else MeshPhase.COAST)
    dy, load = PackedModel.from_params(p).rhs(0.0, y, 0.0, 1.0, region)
    np.testing.assert_allclose(dy, 0.0, atol=1e-14)
    assert load == pytest.approx(f_1m / p.directions[2])


def test_kernel_rhs_matches_model_equations(light):
    """The compiled right-hand side against (2.9) written out here term by term."""
    p = light.replace(k_hr1=(0.2, 0.05), F_e=(0.5, 0.1), f_1v=(0.3,), omega_T=0.7)
    rng = np.random.default_rng(1)
    m = PackedModel.from_params(p)
    a1, a2, a3 = p.directions
    for _ in range(20):
        y = rng.normal(size=14) * 2
        tau, phase, om, al = rng.uniform(0, 10), rng.uniform(0, 10), 1.1, 0.05
        region = MeshPhase.of(y[6], p.b)
        dy, _ = m.rhs(tau, y, phase, om, region, al)
        P = float(mesh_load(y[6], phase, p))
        lp = y[13]
        fe = sum(F * ((r * om)**2 * np.cos(r * phase + ph) + r * al * np.sin(r * phase + ph))
                 for r, (F, ph) in enumerate(zip(p.F_e, p.phi_e), 1))
        f1v = 0.3 * np.cos(0.7 * tau)
        q, v = y[:7], y[7:]
        acc = np.array([
            -2 * p.zeta_1x * v[0] - p.k_1x * q[0] + a1 * (2 * p.zeta_1h * lp + p.k_1h * P),
            -2 * p.zeta_1y * v[1] - p.k_1y * q[1] - a2 * (2 * p.zeta_1h * lp + p.k_1h * P),
            -2 * p.zeta_1z * v[2] - p.k_1z * q[2] - a3 * (2 * p.zeta_1h * lp + p.k_1h * P),
            -2 * p.zeta_2x * v[3] - p.k_2x * q[3] - a1 * (2 * p.zeta_2h * lp + p.k_2h * P),
            -2 * p.zeta_2y * v[4] - p.k_2y * q[4] + a2 * (2 * p.zeta_2h * lp + p.k_2h * P),
            -2 * p.zeta_2z * v[5] - p.k_2z * q[5] + a3 * (2 * p.zeta_2h * lp + p.k_2h * P),
        ])
        lam_acc = (a3 * p.f_1m + a3 * f1v + fe - 2 * a3**2 * p.zeta_h * lp - a3**2 * P
                   - (a1 * acc[0] - a2 * acc[1] - a3 * acc[2] - a1 * acc[3] + a2 * acc[4]
                      + a3 * acc[5]))
        np.testing.assert_allclose(dy[:7], v)
        np.testing.assert_allclose(dy[7:13], acc, rtol=1e-12, atol=1e-12)
        assert dy[13] == pytest.approx(lam_acc, rel=1e-12, abs=1e-12)
