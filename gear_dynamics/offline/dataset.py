"""Labelled data at scale: the twin run over a grid (or random draws) of faults and conditions.

A case is one fault (or none) at one operating point: fault type, member, tooth, severity,
flank, pinion speed, torque and measurement noise. Each runs from the static equilibrium for
``settle_s`` (to its steady state) and is recorded for ``seconds`` more: the DTE with the
case's measurement noise, the shaft angles the encoders read, every accelerometer channel and
the mesh phase, with the label; one NPZ a case and one index table (CSV, and Parquet when
pyarrow is there) with the label, the regime, the response's period and each shaft's
condition indicators. The cases are plain picklable tasks: the local cores or a Dask cluster
run them (:func:`gear_dynamics.study.sweep.run_tasks`), the client writes the files. The same
seed gives the same cases and the same files.

Severity by fault type: ``crack`` the stiffness loss (fraction), ``spall`` the spall depth
(m), ``pitch`` the RMS of random pitch errors on every tooth (m, drawn from the case seed),
``runout`` the runout amplitude (m).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import csv
from dataclasses import asdict, dataclass, field
import itertools
import json
import os
from typing import Any

import numpy as np

from gear_dynamics import __version__
from gear_dynamics.dsp.condition import indicators, ResponsePeriod, synchronous_average
from gear_dynamics.model.faults import MemberFaults, MEMBERS, ToothFaults
from gear_dynamics.model.geometry import RPM
from gear_dynamics.model.steady_state import classify_regime
from gear_dynamics.model.validation import check_real, ParameterError
from gear_dynamics.realtime import VirtualGearPair
from gear_dynamics.sensors import AccelerometerBank, shaft_angles
from gear_dynamics.settings import params_file
from gear_dynamics.study.sweep import run_tasks

#: Fault types, and the field of :class:`MemberFaults` their severity sets.
FAULT_TYPES = {'healthy': None, 'crack': 'stiffness_loss', 'spall': 'spall_depth',
               'pitch': 'pitch_errors', 'runout': 'runout'}
#: Indicators of each shaft in the index table.
INDEX_INDICATORS = ('rms', 'kurtosis', 'crest_factor', 'fm0', 'fm4', 'na4', 'm6a', 'ser',
                    'tsa_peak_tooth')


@dataclass(frozen=True)
class Case:
    """One labelled case.

    Attributes
    ----------
    index : int
        Its number in the dataset.
    fault : str
        'healthy', 'crack', 'spall', 'pitch' or 'runout'.
    member : str
        'pinion' or 'gear' ('' when healthy).
    tooth : int
        The damaged tooth, 1..Z (0 when healthy, or for pitch errors and runout).
    severity : float
        See the module docstring (0 when healthy).
    flank : str
        The flank of a crack or a spall ('drive', 'coast', 'both').
    speed_rpm : float
        Pinion speed, rpm.
    torque_nm : float
        Mean pinion torque, N*m.
    noise_m : float
        RMS of white measurement noise on the DTE, m.
    seed : int
        The case's own seed (its noise, its pitch errors).
    """

    index: int
    fault: str
    member: str
    tooth: int
    severity: float
    flank: str
    speed_rpm: float
    torque_nm: float
    noise_m: float
    seed: int

    def faults(self, z: Mapping[str, int]) -> ToothFaults:
        """The case's tooth faults (``z``: teeth per member)."""
        if self.fault == 'healthy':
            return ToothFaults()
        kw: dict[str, Any] = {}
        if self.fault == 'crack':
            kw = {'tooth': self.tooth, 'stiffness_loss': self.severity, 'flank': self.flank}
        elif self.fault == 'spall':
            kw = {'tooth': self.tooth, 'spall_depth': self.severity, 'flank': self.flank}
        elif self.fault == 'pitch':
            rng = np.random.default_rng(self.seed)
            kw = {'pitch_errors': tuple(self.severity * rng.standard_normal(z[self.member]))}
        elif self.fault == 'runout':
            kw = {'runout': self.severity}
        return ToothFaults(**{self.member: MemberFaults(**kw)})


@dataclass(frozen=True)
class DatasetSpec:
    """What a dataset spans: every list is a grid axis (or the set a random draw takes from).

    Attributes
    ----------
    faults : tuple of str
        Fault types (:data:`FAULT_TYPES`).
    members : tuple of str
        Members a fault is put on.
    teeth : tuple of int
        Teeth a crack or spall is put on; empty: every tooth of the member.
    severities : dict
        Fault type -> its severities (see the module docstring).
    flanks : tuple of str
        Flanks a crack or a spall is put on.
    speeds_rpm, torques_nm, noises_m : tuple of float
        Pinion speeds (rpm), torques (N*m), DTE measurement noise RMS (m). A random draw takes
        speed and torque uniformly between the smallest and largest given.
    settle_s, seconds : float
        Seconds run to the steady state, then recorded, s.
    seed : int
        The dataset's seed.
    """

    faults: tuple[str, ...] = ('healthy', 'crack', 'spall')
    members: tuple[str, ...] = MEMBERS
    teeth: tuple[int, ...] = (7,)
    severities: Mapping[str, tuple[float, ...]] = field(default_factory=lambda: {
        'crack': (0.15, 0.3), 'spall': (2e-6, 5e-6), 'pitch': (1e-6,), 'runout': (2e-6,)})
    flanks: tuple[str, ...] = ('drive',)
    speeds_rpm: tuple[float, ...] = (3375.0,)
    torques_nm: tuple[float, ...] = (96.25,)
    noises_m: tuple[float, ...] = (0.0,)
    settle_s: float = 1.0
    seconds: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for f in self.faults:
            if f not in FAULT_TYPES:
                raise ParameterError('faults', f, 'one of ' + ', '.join(FAULT_TYPES))
            if f != 'healthy' and not self.severities.get(f):
                raise ParameterError(f'severity.{f}', self.severities.get(f), 'at least one')
        for m in self.members:
            if m not in MEMBERS:
                raise ParameterError('members', m, ' or '.join(MEMBERS))
        for key, values in (('speeds_rpm', self.speeds_rpm), ('torques_nm', self.torques_nm),
                            ('noises_m', self.noises_m)):
            if not values:
                raise ParameterError(key, values, 'at least one value')
        check_real('settle_s', self.settle_s, lo=0.0)
        check_real('seconds', self.seconds, lo=0.05)
        for v in self.noises_m:
            check_real('noise', v, lo=0.0)

    def grid(self, z: Mapping[str, int]) -> list[Case]:
        """Every combination; a healthy case once per operating point and noise."""
        out: list[Case] = []
        points = list(itertools.product(self.speeds_rpm, self.torques_nm, self.noises_m))
        for fault in self.faults:
            if fault == 'healthy':
                combos = [('', 0, 0.0, 'drive')]
            else:
                combos = [(m, t, s, fl) for m in self.members
                          for t in (self._teeth(m, z) if fault in ('crack', 'spall') else (0,))
                          for s in self.severities[fault]
                          for fl in (self.flanks if fault in ('crack', 'spall') else ('drive',))]
            for (member, tooth, sev, flank), (speed, torque, noise) in itertools.product(
                    combos, points):
                out.append(self._case(len(out), fault, member, tooth, sev, flank, speed,
                                      torque, noise))
        return out

    def draws(self, n: int, z: Mapping[str, int]) -> list[Case]:
        """``n`` random cases (reproducible from the seed)."""
        rng = np.random.default_rng(self.seed)
        out = []
        for i in range(n):
            fault = self.faults[rng.integers(len(self.faults))]
            member = self.members[rng.integers(len(self.members))]
            teeth = self._teeth(member, z)
            sev = self.severities.get(fault) or (0.0,)
            lo, hi = min(sev), max(sev)
            out.append(self._case(
                i, fault, '' if fault == 'healthy' else member,
                int(teeth[rng.integers(len(teeth))]) if fault in ('crack', 'spall') else 0,
                0.0 if fault == 'healthy' else float(lo + (hi - lo) * rng.random()),
                self.flanks[rng.integers(len(self.flanks))] if fault in ('crack', 'spall')
                else 'drive',
                float(rng.uniform(min(self.speeds_rpm), max(self.speeds_rpm))),
                float(rng.uniform(min(self.torques_nm), max(self.torques_nm))),
                float(self.noises_m[rng.integers(len(self.noises_m))])))
        return out

    def _teeth(self, member: str, z: Mapping[str, int]) -> tuple[int, ...]:
        return self.teeth or tuple(range(1, z[member] + 1))

    def _case(self, index: int, *fields: Any) -> Case:
        return Case(index, *fields, seed=self.seed * 1_000_003 + index)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        d = asdict(self)
        d['severities'] = {k: list(v) for k, v in self.severities.items()}
        return d


@dataclass(frozen=True)
class CaseSetup:
    """What every case shares: the node's parameters (a parameter file's values) and timing."""

    values: Mapping[str, Any]
    settle_s: float
    seconds: float


def run_case(task: tuple[Case, CaseSetup]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Run one case: (its index row, its arrays). A module-level function: it pickles."""
    case, setup = task
    base = params_file.gear_set(dict(setup.values))
    z = base.geometry.teeth
    phys = base.replace(faults=case.faults(z))
    config = params_file.realtime_config(setup.values)
    sim = VirtualGearPair(phys, case.speed_rpm * RPM, torque=case.torque_nm, config=config)
    rate = config.sample_rate
    first = int(round(setup.settle_s * rate))
    batch = sim.advance_to_index(first + int(round(setup.seconds * rate)), catch_up=False)
    channels, seed = params_file.accelerometer_channels(setup.values)
    accel = AccelerometerBank(channels, phys, rate, seed + case.seed).respond(batch)
    keep = slice(first, None)
    rng = np.random.default_rng(case.seed)
    dte = batch.dte[keep] + case.noise_m * rng.standard_normal(batch.dte[keep].size)
    phi = batch.mesh_phase[keep]
    pinion, gear = shaft_angles(phys, phi, batch.rotation_te[keep])
    t = (batch.t_ns[keep] - batch.t_ns[first]) * 1e-9
    arrays = {'t': t, 'dte': dte, 'mesh_phase': phi, 'pinion_angle': pinion,
              'gear_angle': gear,
              **{f'accel_{ch.name}': accel[keep, i] for i, ch in enumerate(channels)}}
    response = ResponsePeriod()
    response.feed(t, phi, batch.dte[keep], batch.dte_rate[keep])
    period = response.period
    row: dict[str, Any] = {**asdict(case),
                           'regime': classify_regime(float(batch.dte[keep].min()),
                                                     float(batch.dte[keep].max()),
                                                     phys.backlash_half, case.torque_nm).label,
                           'response_period': period}
    for member in MEMBERS:
        tsa, revs = synchronous_average(phi / z[member], dte, z[member])
        ind = indicators(tsa, z[member], contact_ratio=phys.faults.contact_ratio,
                         subharmonic_period=period, revolutions=revs)
        row.update({f'{member}_{k}': getattr(ind, k) for k in INDEX_INDICATORS})
    return row, arrays


def write_dataset(cases: Sequence[Case], setup: CaseSetup, directory: str,
                  spec: DatasetSpec | None = None, *, workers: int | None = None,
                  executor: Any = None,
                  progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Run every case and write ``directory``: ``cases/case_NNNNN.npz``, the index, the spec.

    Returns the index rows (also in ``index.csv``, and ``index.parquet`` with pyarrow).
    Each NPZ holds the arrays of :func:`run_case` (SI: s, m, rad, m/s^2 or V) and ``label``,
    the case's row as JSON.
    """
    os.makedirs(os.path.join(directory, 'cases'), exist_ok=True)
    rows = []

    def done(n: int) -> None:
        if progress is not None:
            progress(n)

    results = run_tasks(run_case, [(c, setup) for c in cases], workers=workers,
                        executor=executor, progress=done)
    for case, (row, arrays) in zip(cases, results):
        name = os.path.join('cases', f'case_{case.index:05d}.npz')
        np.savez_compressed(os.path.join(directory, name), label=json.dumps(row), **arrays)
        rows.append({'file': name, **row})
    _write_index(rows, directory)
    meta = {'gear_dynamics': __version__, 'cases': len(rows),
            'spec': spec.to_dict() if spec is not None else None,
            'settle_s': setup.settle_s, 'seconds': setup.seconds,
            'parameters': {k: v for k, v in setup.values.items()}}
    with open(os.path.join(directory, 'dataset.json'), 'w') as f:
        json.dump(meta, f, indent=1, default=float)
    return rows


def _write_index(rows: list[dict[str, Any]], directory: str) -> None:
    with open(os.path.join(directory, 'index.csv'), 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ['file'])
        w.writeheader()
        w.writerows(rows)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    if rows:
        pq.write_table(pa.Table.from_pylist(rows), os.path.join(directory, 'index.parquet'))


def teeth_of(values: Mapping[str, Any]) -> dict[str, int]:
    """Teeth per member of a parameter file's gear set."""
    return params_file.gear_set(dict(values)).geometry.teeth

