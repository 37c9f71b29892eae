"""Tooth faults of the gear pair: a crack, a spall, pitch errors and runout, per member.

A fault belongs to a tooth of the pinion or of the gear (teeth numbered 1..Z; tooth 1 enters
the mesh at mesh phase 0) and acts through that tooth's load share over its engagement
(:mod:`gear_dynamics.model.tooth_kernels`, contact ratio ``contact_ratio``):

* a **crack** lowers the stiffness of one flank (drive, coast or both) by ``stiffness_loss``
  times the tooth's load share: the mesh stiffness g_j(phi) becomes g_j(phi) (1 - L H(s));
* a **spall** (pitting) is a deviation of the tooth's flank surface, ``spall_depth`` times the
  load share, on the member's ``flank``: that flank's contact moves to lambda - shift = +-b;
* **pitch errors** (one per tooth) are TE deviations blended by the load shares: while one
  tooth carries the load the TE is its error, and it passes to the next over the hand-over;
* **runout** is a TE of amplitude ``runout`` once per revolution of that member.

The SI set (:class:`~gear_dynamics.model.params.PhysicalParams`) holds lengths in metres, the
dimensionless set (:class:`~gear_dynamics.model.params.DimensionlessParams`) relative to l.
A healthy pair (every field at its default) packs to an empty vector and integrates to the
same bits as a pair without faults.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from gear_dynamics.model import tooth_kernels as TK
from gear_dynamics.model.validation import check_real, ParameterError

#: The members, in the order of the packed vector.
MEMBERS = ('pinion', 'gear')
#: The flank a crack is on -> its code in the kernels (the MeshPhase of that contact; 0 both).
FLANKS = {'drive': 1, 'coast': -1, 'both': 0}
#: The prefix of every fault key, as the node's ROS parameters and ``--set`` name them.
FAULT_PREFIX = 'faults.'
#: Default total contact ratio of the pair: the paper does not give one; a spiral bevel pair of
#: this size has a transverse ratio near 1.4 and a face ratio near 1.2 (README, Model choices).
DEFAULT_CONTACT_RATIO = 2.5
#: Largest |TE deviation| a fault may add, m: a tenth of a millimetre is a broken tooth.
MAX_DEVIATION = 1e-4


def _set(obj: Any, key: str, value: Any) -> None:
    object.__setattr__(obj, key, value)


@dataclass(frozen=True)
class MemberFaults:
    """The faults of one member (pinion or gear).

    Parameters
    ----------
    tooth : int
        The damaged tooth, 1..Z (0: none); it carries the crack and the spall.
    stiffness_loss : float
        Crack: fraction of the flank's mesh stiffness lost at a full load share, in [0, 0.95].
    flank : str
        The flank of the crack and the spall: 'drive', 'coast' or 'both'.
    spall_depth : float
        Spall: the flank surface's deviation (a TE on that flank) at a full load share, m
        (relative to l in the dimensionless set).
    pitch_errors : tuple of float
        One pitch error per tooth, m (or relative to l); empty for none.
    runout : float
        Runout: amplitude of the once-per-revolution TE, m (or relative to l), >= 0.
    """

    tooth: int = 0
    stiffness_loss: float = 0.0
    flank: str = 'drive'
    spall_depth: float = 0.0
    pitch_errors: tuple[float, ...] = ()
    runout: float = 0.0

    @property
    def healthy(self) -> bool:
        """Whether nothing is wrong with this member."""
        return self == MemberFaults(flank=self.flank)


@dataclass(frozen=True)
class ToothFaults:
    """Tooth faults of both members, and the contact ratio their load shares use.

    Parameters
    ----------
    pinion, gear : MemberFaults
        Each member's faults.
    contact_ratio : float
        Total contact ratio eps: mesh cycles a tooth stays in mesh, in (1, 4].
    """

    pinion: MemberFaults = field(default_factory=MemberFaults)
    gear: MemberFaults = field(default_factory=MemberFaults)
    contact_ratio: float = DEFAULT_CONTACT_RATIO

    def __post_init__(self) -> None:
        _set(self, 'contact_ratio', check_real(FAULT_PREFIX + 'contact_ratio',
                                               self.contact_ratio, lo=1.0, hi=4.0,
                                               lo_open=True))
        for name in MEMBERS:
            _set(self, name, _validated(name, getattr(self, name)))

    @property
    def healthy(self) -> bool:
        """Whether neither member has a fault (the contact ratio then plays no part)."""
        return self.pinion.healthy and self.gear.healthy

    def check_teeth(self, z1: int, z2: int) -> None:
        """Raise ParameterError for a tooth or a pitch-error list that the tooth numbers refuse."""
        for name, z in zip(MEMBERS, (z1, z2)):   # Geometry.teeth's order
            m = getattr(self, name)
            if m.tooth > z:
                raise ParameterError(f'{FAULT_PREFIX}{name}.tooth', m.tooth,
                                     f'0 (none) or a tooth from 1 to Z = {z}')
            if m.pitch_errors and len(m.pitch_errors) != z:
                raise ParameterError(f'{FAULT_PREFIX}{name}.pitch_errors', list(m.pitch_errors),
                                     f'none, or one value per tooth ({z})')

    def scaled(self, factor: float) -> ToothFaults:
        """The same faults with every length multiplied by ``factor`` (SI <-> relative to l)."""
        def member(m: MemberFaults) -> MemberFaults:
            return dataclasses.replace(
                m, spall_depth=m.spall_depth * factor, runout=m.runout * factor,
                pitch_errors=tuple(p * factor for p in m.pitch_errors))
        return ToothFaults(member(self.pinion), member(self.gear), self.contact_ratio)

    def packed(self, z1: int, z2: int) -> np.ndarray:
        """The flat vector the kernels read (empty when healthy): see ``tooth_kernels``."""
        if self.healthy:
            return np.zeros(0)
        self.check_teeth(z1, z2)
        out = np.zeros(TK.F_HEADER)
        out[TK.F_EPS] = self.contact_ratio
        out[TK.F_SPALLED] = float(bool(self.pinion.spall_depth or self.gear.spall_depth))
        pitches = []
        for name, at, z in (('pinion', TK.F_PINION, z1), ('gear', TK.F_GEAR, z2)):
            m = getattr(self, name)
            out[at + TK.M_Z] = z
            out[at + TK.M_TOOTH] = m.tooth
            out[at + TK.M_LOSS] = m.stiffness_loss
            out[at + TK.M_FLANK] = FLANKS[m.flank]
            out[at + TK.M_SPALL] = m.spall_depth
            out[at + TK.M_RUNOUT] = m.runout
            if m.pitch_errors and any(m.pitch_errors):
                out[at + TK.M_PITCH] = TK.F_HEADER + sum(len(p) for p in pitches)
                pitches.append(np.asarray(m.pitch_errors, dtype=float))
            else:
                out[at + TK.M_PITCH] = -1
        return np.ascontiguousarray(np.concatenate([out, *pitches]))

    def as_dict(self) -> dict[str, Any]:
        """Flat keys (``faults.pinion.tooth``, ...), tuples as lists; {} when healthy."""
        return {} if self.healthy else self.all_keys()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ToothFaults:
        """The faults of flat keys (:meth:`as_dict`); a missing key keeps its default.

        Values may be the text of ``--set`` (parsed by :func:`parse_fault`). Raises
        ParameterError naming a key that is not a fault key.
        """
        members: dict[str, dict[str, Any]] = {name: {} for name in MEMBERS}
        ratio = DEFAULT_CONTACT_RATIO
        for key, value in d.items():
            if isinstance(value, str) and key not in _TEXT_KEYS:
                value = parse_fault(key, value)
            if key == FAULT_PREFIX + 'contact_ratio':
                ratio = value
                continue
            name, member_key = _split(key, value)
            members[name][member_key] = tuple(value) if isinstance(value, list) else value
        return cls(*(MemberFaults(**members[name]) for name in MEMBERS), contact_ratio=ratio)

    def replace(self, changes: Mapping[str, Any]) -> ToothFaults:
        """A copy with some flat keys changed (validated again)."""
        return ToothFaults.from_dict({**self.all_keys(), **changes})

    def all_keys(self) -> dict[str, Any]:
        """Every flat key with its value, healthy or not."""
        out: dict[str, Any] = {FAULT_PREFIX + 'contact_ratio': self.contact_ratio}
        for name in MEMBERS:
            for f in dataclasses.fields(MemberFaults):
                v = getattr(getattr(self, name), f.name)
                out[f'{FAULT_PREFIX}{name}.{f.name}'] = list(v) if isinstance(v, tuple) else v
        return out

    def check_deviations(self, limit: float) -> None:
        """Raise ParameterError for a TE deviation beyond +-``limit`` (the SI set: m)."""
        for name in MEMBERS:
            m = getattr(self, name)
            key = f'{FAULT_PREFIX}{name}.'
            check_real(key + 'spall_depth', m.spall_depth, lo=-limit, hi=limit)
            check_real(key + 'runout', m.runout, lo=0.0, hi=limit)
            for i, p in enumerate(m.pitch_errors):
                check_real(f'{key}pitch_errors[{i}]', p, lo=-limit, hi=limit)


#: Every flat fault key: ``faults.contact_ratio`` and ``faults.<member>.<field>``.
FAULT_KEYS = tuple([FAULT_PREFIX + 'contact_ratio']
                   + [f'{FAULT_PREFIX}{name}.{f.name}' for name in MEMBERS
                      for f in dataclasses.fields(MemberFaults)])
_TEXT_KEYS = frozenset(f'{FAULT_PREFIX}{name}.flank' for name in MEMBERS)


def _split(key: str, value: Any) -> tuple[str, str]:
    if key not in FAULT_KEYS:
        raise ParameterError(key, value, 'one of the fault keys ' + ', '.join(FAULT_KEYS))
    _, name, member_key = key.split('.')
    return name, member_key


def parse_fault(key: str, text: str) -> Any:
    """The value of ``--set faults.KEY=TEXT``: a tooth number, a flank, a number or a list."""
    _, field_name = ('', 'contact_ratio') if key == FAULT_PREFIX + 'contact_ratio' \
        else _split(key, text)
    text = text.strip()
    try:
        if field_name == 'flank':
            return text
        if field_name == 'tooth':
            return int(text)
        if field_name == 'pitch_errors':
            return tuple(float(t) for t in text.split(',')) if text else ()
        return float(text)
    except ValueError:
        kind = {'tooth': 'a whole number', 'pitch_errors': 'a comma list of numbers'}
        raise ParameterError(key, text, kind.get(field_name, 'a number')) from None


def _validated(name: str, m: Any) -> MemberFaults:
    key = f'{FAULT_PREFIX}{name}.'
    if not isinstance(m, MemberFaults):
        raise ParameterError(key[:-1], m, 'a MemberFaults instance')
    tooth = m.tooth
    if isinstance(tooth, bool) or not float(tooth).is_integer() or not 0 <= tooth <= 500:
        raise ParameterError(key + 'tooth', tooth, '0 (none) or a tooth number from 1')
    if m.flank not in FLANKS:
        raise ParameterError(key + 'flank', m.flank, 'one of ' + ', '.join(FLANKS))
    loss = check_real(key + 'stiffness_loss', m.stiffness_loss, lo=0.0, hi=0.95)
    spall = check_real(key + 'spall_depth', m.spall_depth)
    runout = check_real(key + 'runout', m.runout, lo=0.0)
    if isinstance(m.pitch_errors, str) or not hasattr(m.pitch_errors, '__iter__'):
        raise ParameterError(key + 'pitch_errors', m.pitch_errors, 'a list of numbers')
    pitch = tuple(m.pitch_errors)
    for i, p in enumerate(pitch):
        check_real(f'{key}pitch_errors[{i}]', p)
    if not any(pitch):
        pitch = ()             # [0.0] is how a ROS parameter says none (no empty typed list)
    if (loss or spall) and not tooth:
        # Named by the damage, which needs its tooth: set the tooth first, clear it last.
        name, value = ('stiffness_loss', loss) if loss else ('spall_depth', spall)
        raise ParameterError(key + name, value, f'0 while {key}tooth is 0 (no tooth): set '
                             'the tooth (1..Z) before a crack or a spall, and clear them '
                             'before the tooth')
    return MemberFaults(int(tooth), loss, m.flank, spall, tuple(float(p) for p in pitch), runout)


def hunting_period(z1: int, z2: int) -> int:
    """Mesh periods after which the same pair of teeth meets again: lcm(Z1, Z2)."""
    return z1 * z2 // math.gcd(z1, z2)


def model_period(faults: ToothFaults, z1: int, z2: int) -> int:
    """Mesh periods over which a pair with these faults repeats: the forcing's own period.

    1 for a healthy pair, Z1 (one pinion revolution) with faults on the pinion alone, Z2 with
    faults on the gear alone, the hunting period lcm(Z1, Z2) with faults on both.
    """
    period = 1
    for m, z in ((faults.pinion, z1), (faults.gear, z2)):
        if not m.healthy:
            period = period * z // math.gcd(period, z)
    return period
