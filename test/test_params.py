import dataclasses
import math

from conftest import examples
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from gear_dynamics.model.geometry import Geometry
from gear_dynamics.model.params import (
    ALL_KEYS,
    DEFAULT_TORQUE,
    DimensionlessParams,
    PhysicalParams,
    with_overrides,
)
from gear_dynamics.model.presets import preset
from gear_dynamics.model.validation import ParameterError


def test_baseline_geometry_numbers():
    g = Geometry()
    assert math.degrees(g.delta1) == pytest.approx(41.987, abs=1e-3)   # MODEL.md: 41.99 deg
    a1, a2, a3 = g.directions
    an, bm, d1 = math.radians(20), math.radians(35), g.delta1
    assert a1 == pytest.approx(math.sin(an) * math.sin(d1) + math.cos(an) * math.sin(bm)
                               * math.cos(d1))
    assert a2 == pytest.approx(math.sin(an) * math.cos(d1) - math.cos(an) * math.sin(bm)
                               * math.sin(d1))
    assert a3 == pytest.approx(math.cos(an) * math.cos(bm))
    assert (a1, a2, a3) == pytest.approx((0.62942, -0.10634, 0.76975), abs=1e-5)
    # A unit normal: the direction cosines square-sum to one.
    assert a1**2 + a2**2 + a3**2 == pytest.approx(1.0)


def test_physical_set_matches_paper_values():
    phys = PhysicalParams()
    s = phys.scaling
    assert s.m_e == pytest.approx(1.0)
    assert s.omega_n == pytest.approx(14142.1356, rel=1e-8)
    d = phys.to_dimensionless(DEFAULT_TORQUE)
    ref = preset('paper-light')
    for f in dataclasses.fields(DimensionlessParams):
        got, want = getattr(d, f.name), getattr(ref, f.name)
        if isinstance(want, tuple):
            assert got == pytest.approx(want, rel=1e-4, abs=1e-12), f.name
        elif isinstance(want, float):
            assert got == pytest.approx(want, rel=1e-4), f.name
    assert s.torque(1.0) == pytest.approx(385.0)          # MODEL.md: f_1m = 1 is ~385 N m
    assert s.pinion_speed(1.0) == pytest.approx(392.8, abs=0.1)  # ~3750 rpm


@pytest.mark.parametrize('name', ['paper-light', 'paper-heavy'])
def test_dimensionless_round_trip_is_exact(name):
    d = preset(name).replace(k_hm1=2.0, k_hr2=(0.1, 0.05))
    phys = PhysicalParams.from_dimensionless(d, omega_n=9000.0, m_e=1.3, backlash_half=40e-6)
    back = phys.to_dimensionless(phys.scaling.torque(d.f_1m))
    for f in dataclasses.fields(DimensionlessParams):
        got, want = getattr(back, f.name), getattr(d, f.name)
        if isinstance(want, (float, tuple)):
            assert got == pytest.approx(want, rel=1e-12, abs=1e-15), f.name
    assert phys.scaling.omega_n == pytest.approx(9000.0, rel=1e-12)


def test_inconsistent_mesh_damping_is_refused():
    with pytest.raises(ParameterError, match='zeta_1h'):
        PhysicalParams.from_dimensionless(preset('paper-light').replace(zeta_1h=0.3),
                                          omega_n=1e4)


@pytest.mark.parametrize('key,value,allowed', [
    ('zeta_1x', float('nan'), 'finite'),
    ('k_2z', -1.0, '> 0'),
    ('k_hm1', 0.0, '> 0'),
    ('b', float('inf'), 'finite'),
    ('F_e', ('a',), 'finite'),
    ('k_hr1', (0.7, 0.4), 'stay positive'),
    ('zeta_h', True, 'finite real'),
])
def test_bad_value_names_key_value_and_range(key, value, allowed):
    with pytest.raises(ParameterError) as e:
        preset('paper-light').replace(**{key: value})
    msg = str(e.value)
    assert e.value.key.startswith(key) and allowed in msg and key in msg


def test_bad_physical_values():
    with pytest.raises(ParameterError, match='m1 = -4.0'):
        PhysicalParams(m1=-4.0)
    with pytest.raises(ParameterError, match='z1'):
        Geometry(z1=3)


def test_group_keys_and_text_overrides():
    d = with_overrides(preset('paper-light'), {'k_ij': '3.5', 'F_e': '0.1,0.02',
                                               'alpha_n_deg': '22'})
    assert all(getattr(d, f'k_{a}') == 3.5 for a in ('1x', '1y', '1z', '2x', '2y', '2z'))
    assert d.F_e == (0.1, 0.02) and d.phi_e == (0.0, 0.0)
    assert d.geometry.alpha_n_deg == 22.0
    with pytest.raises(ParameterError, match='one of the keys'):
        with_overrides(d, {'k_hm3': 1.0})
    assert 'zeta_ij' in ALL_KEYS and 'k_hm2' in ALL_KEYS


@settings(max_examples=examples(200), deadline=None)
@given(key=st.sampled_from(['zeta_1y', 'k_1z', 'zeta_h', 'k_hm2', 'b', 'f_1m', 'omega_T']),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-10**9, 10**9)))
def test_validation_property(key, value):
    """Any value is either accepted unchanged (as a float) or refused naming the key."""
    try:
        d = preset('paper-light').replace(**{key: value})
    except ParameterError as e:
        # Either the key itself, or a cross-key rule (k_hr2 against a new k_hm2) naming it.
        assert key in str(e)
        assert e.key == key and repr(value) in str(e) or e.key == 'k_hr2' and key == 'k_hm2'
    else:
        assert math.isfinite(getattr(d, key)) and getattr(d, key) == float(value)


def test_parameter_sets_round_trip_through_json_exactly():
    import json

    from gear_dynamics.model.geometry import Geometry
    from gear_dynamics.model.params import DimensionlessParams, PhysicalParams
    from gear_dynamics.realtime import RealtimeConfig
    phys = PhysicalParams(khm1=2.4e8, khr1=(1e7, 3e6), phi_hr1=(0.1, -0.2), T1v=(5.0,),
                          omega_T=30.0, khm_ref=2.2e8, geometry=Geometry(z1=17, z2=41))
    assert PhysicalParams.from_dict(json.loads(json.dumps(phys.as_dict()))) == phys
    dim = phys.to_dimensionless(torque=150.0)
    assert DimensionlessParams.from_dict(json.loads(json.dumps(dim.as_dict()))) == dim
    for cfg in (RealtimeConfig(), RealtimeConfig(torque_slew=4000.0, speed_min=0.5)):
        text = json.dumps(cfg.to_dict(), allow_nan=False)    # inf is written as null
        assert RealtimeConfig.from_dict(json.loads(text)) == cfg
    with pytest.raises(ParameterError, match='T1m'):
        PhysicalParams.from_dict({**phys.as_dict(), 'T1m': 96.25})
    with pytest.raises(ParameterError, match='slew'):
        RealtimeConfig.from_dict({'slew': 1.0})
