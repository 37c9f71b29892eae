"""Tooth faults in the model: load shares, the crack, the TE deviations, validation, exactness."""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gear_dynamics.model import kernels as K
from gear_dynamics.model import tooth_kernels as TK
from gear_dynamics.model.faults import hunting_period, MemberFaults, ToothFaults
from gear_dynamics.model.gear_pair import (
    flank_shift,
    mesh_load,
    mesh_stiffness,
    MeshPhase,
    PackedModel,
    static_te,
)
from gear_dynamics.model.params import DimensionlessParams, PhysicalParams, with_overrides
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import VirtualGearPair
from gear_dynamics.settings import params_file

Z1, Z2 = 36, 40


def shares(x: float, eps: float) -> list[float]:
    """Every tooth cycle's load share at mesh cycle x."""
    return [TK.load_share(x - m, eps)[0] for m in range(math.floor(x) - 5, math.floor(x) + 1)
            if 0.0 <= x - m < eps]


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 500.0), st.floats(1.05, 4.0))
@example(0.0, 2.0).via('a tooth entering exactly')
@example(1.25, 2.5).via('the middle of a tooth of the default contact ratio')
def test_load_shares_sum_to_one(x: float, eps: float) -> None:
    assert sum(shares(x, eps)) == pytest.approx(1.0, abs=1e-12)
    assert all(-1e-15 <= s <= 1.0 + 1e-15 for s in shares(x, eps))


@pytest.mark.parametrize('eps', [1.3, 2.0, 2.5, 3.7])
def test_load_share_derivatives_match_finite_differences(eps: float) -> None:
    s = np.linspace(0.01, eps - 0.01, 97)
    h = 1e-6
    for si in s:
        v, dv, ddv = TK.load_share(si, eps)
        vp, vm = TK.load_share(si + h, eps)[0], TK.load_share(si - h, eps)[0]
        assert dv == pytest.approx((vp - vm) / (2 * h), abs=1e-6)
        dp, dm = TK.load_share(si + h, eps)[1], TK.load_share(si - h, eps)[1]
        assert ddv == pytest.approx((dp - dm) / (2 * h), abs=1e-4)   # S''' jumps at knots


def test_a_tooth_alone_in_contact_carries_the_whole_load() -> None:
    # eps = 1.6: single contact from 0.6 to 1 mesh cycle into the engagement.
    for s in (0.6, 0.7, 0.99):
        assert TK.load_share(s, 1.6)[0] == pytest.approx(1.0, abs=1e-15)
    assert TK.load_share(0.0, 1.6)[0] == 0.0 and TK.load_share(1.6, 1.6)[0] == 0.0


def _dimless(**members) -> DimensionlessParams:
    return DimensionlessParams(faults=ToothFaults(**members))


def test_a_crack_lowers_its_flank_by_the_loss_times_the_load_share() -> None:
    loss, eps = 0.3, 2.5
    p = _dimless(pinion=MemberFaults(tooth=7, stiffness_loss=loss))
    healthy = DimensionlessParams()
    # Pinion tooth 7 is in mesh over cycles 6 + k Z1 .. + eps.
    x = np.linspace(0.0, 3 * Z1, 20001)
    phase = 2 * np.pi * x
    drive = mesh_stiffness(phase, p, MeshPhase.DRIVE) / mesh_stiffness(phase, healthy,
                                                                       MeshPhase.DRIVE)
    expected = np.ones_like(x)
    for m in (6, 6 + Z1, 6 + 2 * Z1):
        s = x - m
        inside = (s >= 0) & (s < eps)
        expected[inside] = [1 - loss * TK.load_share(v, eps)[0] for v in s[inside]]
    np.testing.assert_allclose(drive, expected, rtol=0, atol=1e-14)
    assert drive.min() < 1 - 0.9 * loss                       # the full loss is reached
    np.testing.assert_array_equal(mesh_stiffness(phase, p, MeshPhase.COAST),
                                  mesh_stiffness(phase, healthy, MeshPhase.COAST))


def test_the_gear_tooth_repeats_every_z2_mesh_cycles() -> None:
    p = _dimless(gear=MemberFaults(tooth=3, stiffness_loss=0.2, flank='coast'))
    x = np.array([2 + 1.25, 2 + Z2 + 1.25, 2 + 1.25 + Z1])     # tooth 3 enters at cycle 2
    g = mesh_stiffness(2 * np.pi * x, p, MeshPhase.COAST)
    h = mesh_stiffness(2 * np.pi * x, DimensionlessParams(), MeshPhase.COAST)
    ratio = g / h
    assert ratio[0] == pytest.approx(ratio[1], abs=1e-12) and ratio[0] < 0.85
    assert ratio[2] == 1.0


def test_pitch_errors_and_runout_add_their_te_and_a_spall_shifts_its_flank() -> None:
    eps = 2.5
    pitch = tuple(0.01 * np.sin(np.arange(Z1)))
    p = _dimless(pinion=MemberFaults(tooth=5, spall_depth=0.2, pitch_errors=pitch,
                                     runout=0.05, flank='drive'))
    x = np.linspace(0.0, 2 * Z1, 5001)
    phase = 2 * np.pi * x
    e = static_te(phase, p) - static_te(phase, DimensionlessParams())
    expected = 0.05 * np.sin(2 * np.pi * x / Z1)
    spall = np.zeros_like(x)
    for i, xi in enumerate(x):
        for m in range(math.floor(xi) - 3, math.floor(xi) + 1):
            if 0 <= xi - m < eps:
                expected[i] += pitch[m % Z1] * TK.load_share(xi - m, eps)[0]
                if m % Z1 == 4:
                    spall[i] += 0.2 * TK.load_share(xi - m, eps)[0]
    np.testing.assert_allclose(e, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(flank_shift(phase, p, MeshPhase.DRIVE), spall, rtol=0, atol=1e-14)
    assert not flank_shift(phase, p, MeshPhase.COAST).any()
    # The mesh load sees the shifted contact: drive contact only beyond b + shift.
    lam = 1.0 + 0.5 * spall.max()
    middle = np.argmax(spall)
    assert mesh_load(lam, phase[middle], p) == 0.0 < mesh_load(lam, phase[0], p)


@pytest.mark.parametrize('alpha', [0.0, 0.003])
def test_the_fault_forcing_is_minus_the_second_derivative_of_their_te(alpha: float) -> None:
    p = _dimless(pinion=MemberFaults(runout=0.1),
                 gear=MemberFaults(pitch_errors=tuple(0.02 * np.cos(np.arange(Z2)))))
    flt = PackedModel.from_params(p).flt
    omega, phi0, h = 0.9, 2 * np.pi * 1.3, 1e-3

    def e(tau: float) -> float:
        phase = phi0 + omega * tau + 0.5 * alpha * tau * tau
        return float(static_te(phase, p) - static_te(phase, DimensionlessParams()))

    for tau in np.linspace(0.0, 20.0, 41):
        phase = phi0 + omega * tau + 0.5 * alpha * tau * tau
        _, fe, _ = TK.fault_inputs(phase, omega + alpha * tau, alpha, 1, flt)
        second = (e(tau + h) - 2 * e(tau) + e(tau - h)) / h**2
        assert fe == pytest.approx(-second, abs=2e-5)


def test_a_healthy_pair_packs_no_faults_and_an_idle_fault_path_changes_no_bit() -> None:
    assert PackedModel.from_params(DimensionlessParams()).flt.size == 0
    # A tooth named without any damage runs the fault path with nothing to do: same bits.
    idle = PhysicalParams(faults=ToothFaults(pinion=MemberFaults(tooth=7)))
    assert PackedModel.from_params(idle.to_dimensionless(96.25)).flt.size > 0
    runs = []
    for phys in (PhysicalParams(), idle):
        sim = VirtualGearPair(phys, 330.0)
        runs.append(sim.advance_to_index(4000, catch_up=False))
    for field in ('dte', 'mesh_force', 'rotation_te', 'state'):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))


def test_a_coast_crack_changes_nothing_without_coast_contact() -> None:
    coast = PhysicalParams(faults=ToothFaults(pinion=MemberFaults(tooth=7, stiffness_loss=0.3,
                                                                 flank='coast')))
    drive = PhysicalParams(faults=ToothFaults(pinion=MemberFaults(tooth=7, stiffness_loss=0.3)))
    out = {}
    for name, phys in (('healthy', PhysicalParams()), ('coast', coast), ('drive', drive)):
        out[name] = VirtualGearPair(phys, 353.4).advance_to_index(20000, catch_up=False).dte
    assert out['healthy'].min() > 0                  # never on the coast flank
    np.testing.assert_array_equal(out['coast'], out['healthy'])
    assert np.abs(out['drive'] - out['healthy']).max() > 1e-7


def test_si_and_dimensionless_faults_scale_with_the_backlash() -> None:
    phys = PhysicalParams(faults=ToothFaults(
        pinion=MemberFaults(tooth=3, spall_depth=3.5e-6, runout=7e-6),
        gear=MemberFaults(pitch_errors=(1e-6,) * Z2)))
    d = phys.to_dimensionless(96.25)
    assert d.faults.pinion.spall_depth == pytest.approx(0.1)
    assert d.faults.pinion.runout == pytest.approx(0.2)
    assert d.faults.gear.pitch_errors[0] == pytest.approx(1e-6 / 35e-6)
    back = PhysicalParams.from_dimensionless(d, omega_n=phys.scaling.omega_n,
                                             m_e=phys.scaling.m_e, backlash_half=35e-6)
    assert back.faults.pinion.spall_depth == pytest.approx(3.5e-6)
    assert PhysicalParams.from_dict(phys.as_dict()) == phys
    assert 'faults.pinion.tooth' not in PhysicalParams().as_dict()   # healthy: as before


@pytest.mark.parametrize('key, value, words', [
    ('faults.pinion.tooth', 37, 'Z = 36'),
    ('faults.gear.tooth', -1, 'tooth number'),
    ('faults.pinion.stiffness_loss', 0.99, '<= 0.95'),
    ('faults.gear.flank', 'top', 'drive, coast, both'),
    ('faults.pinion.pitch_errors', [1e-6, 2e-6], 'one value per tooth (36)'),
    ('faults.gear.spall_depth', 2e-4, '<= 0.0001'),
    ('faults.pinion.runout', -1e-6, '>= 0'),
    ('faults.contact_ratio', 1.0, '> 1'),
])
def test_a_bad_fault_names_its_key_value_and_range(key: str, value, words: str) -> None:
    values = {key: value}
    if key.endswith(('stiffness_loss', 'spall_depth')):
        values[key.rsplit('.', 1)[0] + '.tooth'] = 1
    with pytest.raises(ParameterError) as e:
        params_file.gear_set(values)
    assert e.value.key.startswith(key) and words in str(e.value)


def test_a_crack_or_spall_needs_its_tooth_and_says_so() -> None:
    for key in ('faults.pinion.stiffness_loss', 'faults.gear.spall_depth'):
        with pytest.raises(ParameterError) as e:
            params_file.gear_set({key: 0.2 if 'loss' in key else 1e-6})
        assert e.value.key == key and 'tooth is 0 (no tooth): set the tooth' in str(e.value)


def test_faults_through_the_parameter_file_and_set(tmp_path) -> None:
    values = {'faults.pinion.tooth': 7, 'faults.pinion.stiffness_loss': 0.3,
              'faults.pinion.flank': 'both', 'faults.gear.runout': 2e-6,
              'faults.gear.pitch_errors': [0.0], 'gear.khm1': 2.2e8}
    phys = params_file.gear_set(values)
    assert phys.faults.pinion == MemberFaults(7, 0.3, 'both')
    assert phys.faults.gear.runout == 2e-6 and phys.faults.gear.pitch_errors == ()
    path = tmp_path / 'faulty.yaml'
    params_file.dump(phys, str(path))
    back = params_file.gear_set(params_file.load(str(path)))
    assert back.faults == phys.faults and back.khm1 == phys.khm1
    d = with_overrides(DimensionlessParams(), {'faults.gear.tooth': '4',
                                               'faults.gear.stiffness_loss': '0.2',
                                               'faults.gear.flank': 'coast'})
    assert d.faults.gear == MemberFaults(4, 0.2, 'coast')
    with pytest.raises(ParameterError, match='faults.gear.tooth'):
        with_overrides(DimensionlessParams(), {'faults.gear.tooth': 'x'})


def test_the_hunting_period() -> None:
    assert hunting_period(36, 40) == 360
    assert hunting_period(13, 41) == 533


def test_the_kernels_packed_tuple_is_what_they_read() -> None:
    m = PackedModel.from_params(_dimless(pinion=MemberFaults(tooth=1, stiffness_loss=0.5)))
    assert len(m.arrays) == 6 and m.arrays[5] is m.flt
    # Mid-engagement of tooth 1 (cycle 1.25): the trace's mesh load sees the crack too.
    phase = 2 * np.pi * 1.25
    healthy = K.mesh_load(1.5, phase, 1, PackedModel.from_params(DimensionlessParams()).arrays)
    assert K.mesh_load(1.5, phase, 1, m.arrays) == pytest.approx(
        healthy * (1 - 0.5 * TK.load_share(1.25, 2.5)[0]), rel=1e-14)


def _dte(faults: ToothFaults, speed: float = 353.4, torque: float = 96.25,
         n: int = 20000) -> np.ndarray:
    sim = VirtualGearPair(PhysicalParams(faults=faults), speed, torque=torque)
    return sim.advance_to_index(n, catch_up=False).dte


def test_a_spall_acts_on_its_flank_only() -> None:
    spall = {f: ToothFaults(pinion=MemberFaults(tooth=7, spall_depth=3e-6, flank=f))
             for f in ('drive', 'coast', 'both')}
    healthy = _dte(ToothFaults())
    assert healthy.min() > -35e-6                    # never on the coast flank
    np.testing.assert_array_equal(_dte(spall['coast']), healthy)
    np.testing.assert_array_equal(_dte(spall['both']), _dte(spall['drive']))
    assert np.abs(_dte(spall['drive']) - healthy).max() > 1e-7
    # Double-sided impacts (20 N*m at 2000 rpm): now the coast-flank spall shows.
    rattle = dict(speed=209.44, torque=20.0, n=40000)
    healthy = _dte(ToothFaults(), **rattle)
    assert healthy.min() < -35e-6 < 35e-6 < healthy.max()
    assert np.abs(_dte(spall['coast'], **rattle) - healthy).max() > 1e-7


def test_a_slow_drive_flank_spall_deepens_the_dte_by_its_depth() -> None:
    # Quasi-static (20 rpm, 12 Hz mesh against 2.3 kHz natural): lambda - shift follows the load,
    # so lambda itself follows the spall's shift d H(s) over tooth 7's engagement.
    depth = 2e-6
    spalled = ToothFaults(pinion=MemberFaults(tooth=7, spall_depth=depth))
    sim = VirtualGearPair(PhysicalParams(faults=spalled), 2.1)
    b = sim.advance_to_index(40000, catch_up=False)
    ref = VirtualGearPair(PhysicalParams(), 2.1).advance_to_index(40000, catch_up=False)
    x = b.mesh_phase / (2 * np.pi)
    s = x - 6.0
    inside = (s >= 0) & (s < 2.5)
    assert inside.sum() > 1000
    expected = depth * np.array([TK.load_share(v, 2.5)[0] for v in s[inside]])
    np.testing.assert_allclose((b.dte - ref.dte)[inside], expected, atol=0.03 * depth)
