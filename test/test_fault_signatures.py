"""The signatures of tooth faults in the twin's DTE, read by the condition indicators.

The issue's checks: a healthy pair at a period-1 point shows no shaft orders; a healthy pair
on a period-6 attractor fools a naive SER and not one that knows the response's period; a
crack shows on its own shaft at its own tooth, more with a larger loss, on the coast flank
only once the coast flank touches.
"""

import numpy as np
import pytest

from gear_dynamics.dsp.condition import indicators, ResponsePeriod, synchronous_average
from gear_dynamics.model.faults import MemberFaults, ToothFaults
from gear_dynamics.model.geometry import RPM
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.steady_state import classify_regime
from gear_dynamics.realtime import VirtualGearPair

Z = {'pinion': 36, 'gear': 40}
SETTLE_S, RUN_S = 2.0, 3.0
# An as-manufactured pair: random pitch errors of 1 um rms on both members, 1 um runout.
_rng = np.random.default_rng(11)
AS_MADE = {m: MemberFaults(pitch_errors=tuple(1e-6 * _rng.standard_normal(z)), runout=1e-6)
           for m, z in Z.items()}


def steady(faults: ToothFaults, rpm: float, torque: float = 96.25):
    """The steady DTE of a run from rest: its indicators per shaft, period and regime."""
    sim = VirtualGearPair(PhysicalParams(faults=faults), rpm * RPM, torque=torque)
    rate = sim.config.sample_rate
    b = sim.advance_to_index(int(rate * (SETTLE_S + RUN_S)), catch_up=False)
    k = int(rate * SETTLE_S)
    t, phi, x = b.t_ns[k:] * 1e-9, b.mesh_phase[k:], b.dte[k:]
    response = ResponsePeriod()
    response.feed(t - t[0], phi, x, b.dte_rate[k:])
    out = {'period': response.period,
           'regime': classify_regime(x.min(), x.max(), 35e-6, torque).label}
    for member, z in Z.items():
        tsa, revs = synchronous_average(phi / z, x, z)
        out[member] = indicators(tsa, z, subharmonic_period=out['period'], revolutions=revs)
        out[member + '_naive'] = indicators(tsa, z)
    return out


def crack(member: str, tooth: int, loss: float, flank: str = 'drive',
          background: bool = False) -> ToothFaults:
    parts = dict(AS_MADE) if background else {}
    base = parts.get(member, MemberFaults())
    parts[member] = MemberFaults(tooth, loss, flank, 0.0, base.pitch_errors, base.runout)
    return ToothFaults(**parts)


def test_a_healthy_period_1_pair_has_no_shaft_orders() -> None:
    r = steady(ToothFaults(), 3375)
    assert r['regime'] == 'none' and r['period'] == 1
    for member in Z:
        assert r[member].ser < 1e-3, member


def test_a_healthy_subharmonic_fools_a_naive_ser_and_not_the_period_aware_one() -> None:
    r = steady(ToothFaults(), 3000)
    assert r['period'] == 6                       # the period-6 attractor from rest
    # Z1 / 6 = 6 pinion orders: mesh order 1 +- 6 is on the sidebands.
    assert r['pinion_naive'].ser > 0.05
    assert r['pinion'].ser < 1e-3
    assert {30, 42} <= set(r['pinion'].excluded_orders)
    # A crack on the same attractor still shows, on the sidebands the subharmonic leaves.
    cracked = steady(crack('pinion', 7, 0.3), 3000)
    assert cracked['pinion'].ser > 0.01 and cracked['pinion'].tsa_peak_tooth in (6, 7, 8)


@pytest.mark.parametrize('member, tooth', [('pinion', 7), ('gear', 12)])
def test_a_crack_shows_on_its_shaft_at_its_tooth_and_grows_with_the_loss(member: str,
                                                                        tooth: int) -> None:
    other = 'gear' if member == 'pinion' else 'pinion'
    healthy = steady(ToothFaults(**AS_MADE), 3375)
    light = steady(crack(member, tooth, 0.15, background=True), 3375)
    heavy = steady(crack(member, tooth, 0.30, background=True), 3375)
    assert healthy[member].ser < light[member].ser < heavy[member].ser
    assert healthy[member].fm4 < light[member].fm4 < heavy[member].fm4
    for r in (light, heavy):
        assert abs(r[member].tsa_peak_tooth - tooth) <= 1
        # Its sidebands are at its own shaft's orders: the other shaft's TSA hardly moves.
        assert r[other].ser < 0.2 * r[member].ser
    # A perfect pair (no pitch errors): the crack is a clean pulse; FM4 is scale-free.
    clean = steady(crack(member, tooth, 0.15), 3375)
    assert clean[member].fm4 > 3 * steady(ToothFaults(), 3375)[member].fm4


def test_a_coast_flank_crack_shows_once_double_sided_impacts_begin() -> None:
    coast = crack('pinion', 7, 0.3, flank='coast')
    single = steady(coast, 3375)
    assert single['regime'] == 'none'
    assert single['pinion'].ser < 1e-3            # the coast flank never touches
    # 20 N*m at 2000 rpm: a period-2 response with double-sided impacts.
    healthy = steady(ToothFaults(), 2000, torque=20.0)
    assert healthy['regime'] == 'double' and healthy['period'] == 2
    assert healthy['pinion'].ser < 1e-3
    light = steady(crack('pinion', 7, 0.15, flank='coast'), 2000, torque=20.0)
    heavy = steady(coast, 2000, torque=20.0)
    assert 0.01 < light['pinion'].ser < heavy['pinion'].ser
    for r in (light, heavy):
        assert abs(r['pinion'].tsa_peak_tooth - 7) <= 1
        assert r['gear'].ser < 0.1 * r['pinion'].ser


def test_analyze_and_condition_read_a_crack_from_recordings(tmp_path, capsys):
    import json

    from gear_dynamics.cli import main as cli
    cracked = tmp_path / 'crack.yaml'
    cracked.write_text('/**:\n  ros__parameters:\n    faults:\n      pinion:\n'
                       '        tooth: 7\n        stiffness_loss: 0.3\n')
    runs = []
    for name, extra in (('healthy', []), ('cracked', ['--params-file', str(cracked)])):
        assert cli(['runup', *extra, '--from', '3375', '--to', '3375', '--rate', '1',
                    '--dwell', '1.5', '--out', str(tmp_path / name), '--no-progress']) == 0
        runs.append(str(next((tmp_path / name).iterdir())))
    capsys.readouterr()
    assert cli(['analyze', runs[1], '--json']) == 0
    section = json.loads(capsys.readouterr().out)['condition']
    assert section['pinion']['tsa_peak_tooth'] == 7 and section['pinion']['ser'] > 0.05
    assert set(section['accelerometers']) == {'pinion_radial', 'gear_radial'}
    assert '_tsa' not in section
    plot = tmp_path / 'tsa.png'
    assert cli(['condition', *runs, '--json', '--plot', str(plot)]) == 0
    healthy, crack = json.loads(capsys.readouterr().out)
    assert healthy['pinion']['ser'] < 1e-3 < crack['pinion']['ser']
    assert crack['pinion'] == section['pinion']
    assert plot.stat().st_size > 20_000
