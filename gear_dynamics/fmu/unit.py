"""The twin as a co-simulation unit: FMI's life cycle over :class:`VirtualGearPair`, without FMI.

What both FMU adapters (:mod:`gear_dynamics.fmu.slaves`) call, testable without building an
FMU: set and get variables by name, start at a time, step from a communication point over any
step, copy and restore the whole state.

Time: the twin's sample grid starts at the start time (sample k at ``t_start + k /
sample_rate``, the parameter file's ``rates.sample_rate``). A step to ``t + h`` integrates the
whole samples up to it (:meth:`VirtualGearPair.sample_index_at`); the outputs are those of the
last sample at or before the communication point (at most one sample period old: none when the
points fall on the grid, as 1 ms points do on the 20 kHz grid). A step shorter than a sample
integrates nothing and leaves the outputs as they were. Inputs set before a step are applied at
its first sample boundary, as the node applies a command; the parameter file's slew limits
shape them as in the node.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from gear_dynamics.fmu.interface import (
    BEARING_OUTPUTS,
    DTE_ORDERS,
    Interface,
    slot_name,
)
from gear_dynamics.model import kernels as K
from gear_dynamics.model.gear_pair import MeshPhase, rotation_te
from gear_dynamics.model.geometry import GEOMETRY_KEYS
from gear_dynamics.model.params import PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import STEP_KEY, VirtualGearPair
from gear_dynamics.realtime.outputs import ORDERS_RATE
from gear_dynamics.realtime.samples import Samples
from gear_dynamics.sensors import AccelerometerBank
from gear_dynamics.settings.params_file import GEAR_PREFIX, gear_set, realtime_config

#: Most samples the accelerometers wait for before they are fed unread (0.1 s at 20 kHz): what
#: an importer that never reads them keeps.
ACCEL_FLUSH = 2000
#: Output -> the group of outputs computed with it at its first read after a step.
_GROUP_OF = {'dte': 'dte', 'contact': 'dte', 'dte_rate': 'dte_rate', 'mesh_force': 'mesh_force',
             'mesh_torque': 'mesh_force', 'rotation_te': 'rotation_te',
             'mesh_phase': 'mesh_phase', 'impact_state': 'window', 'dte_peak_to_peak': 'window',
             'applied_speed': 'kinematics', 'applied_torque': 'kinematics',
             'mesh_frequency': 'kinematics', 'resets': 'kinematics',
             **{name: 'bearing' for name in BEARING_OUTPUTS}}
_OUTPUT_GROUPS = frozenset(_GROUP_OF.values())
#: Input name -> the twin's command key its refusals name.
_INPUT_KEYS = {'speed_command': 'pinion_speed', 'torque_command': 'pinion_torque'}


def variable_name(e: ParameterError, changed: tuple[str, ...] = ()) -> str:
    """A core refusal in the FMU's words: the variable, the value and the rule.

    ``khr1[0]`` is ``gear.khr1[1]``; the stability of the fixed step, which no single key
    owns, names the parameters ``changed``.
    """
    if e.key == STEP_KEY:
        culprits = ', '.join(changed) or 'the gear set'
        return f'{culprits}: refused, the fixed real-time step would be unstable ({e.allowed})'
    base, bracket, rest = e.key.partition('[')
    if base in PHYSICAL_SPEC or base in GEOMETRY_KEYS:
        name = GEAR_PREFIX + base
        name = slot_name(name, int(rest.rstrip(']'))) if bracket else name
    else:
        name = _INPUT_KEYS.get(base, e.key)
    value = list(e.value) if isinstance(e.value, tuple) else e.value
    return f'{name} = {value!r} is not allowed: {e.allowed}'


class CoSimulationUnit:
    """The gear pair stepped by an importer's communication points.

    Parameters
    ----------
    iface : Interface
        The variables, with the parameter file's start values
        (:func:`gear_dynamics.fmu.interface.interface`).
    """

    def __init__(self, iface: Interface) -> None:
        self.interface = iface
        self._variables = iface.by_name
        self.values: dict[str, Any] = iface.start_values
        self.outputs: dict[str, Any] = {v.name: 0 if v.kind == 'int' else 0.0
                                        for v in iface.of('output')}
        self.config = realtime_config(iface.settings)
        self.twin: VirtualGearPair | None = None
        self.accelerometers: AccelerometerBank | None = None
        self._changed: list[str] = []      # parameters set since the last step
        self.refusal: str | None = None    # why the last start or step was refused
        self.time = 0.0                    # the communication point reached, s
        # The orders are computed at the node's rates.orders_rate, on the sample grid: at the
        # first communication point in each period of that many samples.
        rate = float(iface.settings.get('rates.orders_rate', ORDERS_RATE))
        self._orders_every = max(1, round(self.config.sample_rate / rate))
        self._orders_block = -1
        # Outputs are computed when first read after a step (an importer that reads three of
        # them pays for three): from the last step's samples, and the accelerometers from the
        # samples not yet fed to them (the bank gives the same signals however its samples are
        # cut, AccelerometerBank), fed at a read or once ACCEL_FLUSH of them wait.
        self._last: Samples | None = None
        self._stale: set[str] = set()      # the output groups not computed since the step
        self._pending: list[Samples] = []
        self._pending_samples = 0
        self._accel_names = frozenset(f'accel.{ch.name}' for ch in iface.channels)

    # ------------------------------------------------------------------ variables

    def set(self, name: str, value: Any) -> None:
        """Set a parameter or an input (a parameter acts at the next step; checked there)."""
        var = self._variables[name]
        if var.causality == 'output':
            raise KeyError(f'{name} is an output')
        self.values[name] = value
        if var.causality == 'parameter' and name not in self._changed:
            self._changed.append(name)

    def get(self, name: str) -> Any:
        """A variable's value now (an output: at the last sample)."""
        if name in self.outputs:
            group = _GROUP_OF.get(name)
            if group in self._stale:
                self._stale.discard(group)
                getattr(self, '_out_' + group)()
            elif self._pending and name in self._accel_names:
                self._respond()
            return self.outputs[name]
        return self.values[name]

    # ------------------------------------------------------------------ life cycle

    def _gear_set(self) -> PhysicalParams:
        return gear_set(self.interface.gear_values(self.values))

    def start(self, t_start: float) -> str | None:
        """Build the twin at the static equilibrium of the start values, sample 0 at ``t_start``.

        Returns None, or the refusal (a parameter or input out of range) in one line.
        """
        try:
            phys = self._gear_set()
            self.twin = VirtualGearPair(phys, float(self.values['pinion_speed']),
                                        torque=float(self.values['pinion_torque']),
                                        config=self.config, t0=float(t_start))
        except ParameterError as e:
            self.refusal = variable_name(e, tuple(self._changed))
            return self.refusal
        self._changed.clear()
        self.twin.take_events()
        self.accelerometers = AccelerometerBank(self.interface.channels, phys,
                                                self.config.sample_rate, seed=self.interface.seed)
        self._rest_outputs()
        self.refusal = None
        self.time = float(t_start)
        return None

    def step(self, t: float, h: float) -> str | None:
        """Advance from communication point ``t`` over ``h`` seconds (any h >= 0).

        Returns None, or the refusal in one line: a parameter or input out of range (the
        twin keeps its previous gear set and commands, and does not move).
        """
        twin = self.twin
        if twin is None:
            self.refusal = self.refusal or 'the unit was not started'
            return self.refusal
        try:
            if self._changed:
                phys = self._gear_set()
                # The outputs so far are told in the gear set they ran with, the
                # accelerometers fed with it.
                for group in sorted(self._stale):
                    getattr(self, '_out_' + group)()
                self._stale.clear()
                if self._pending:
                    self._respond()
                twin.set_physical(phys)
                self.accelerometers.phys = phys
            speed = float(self.values['pinion_speed'])
            torque = float(self.values['pinion_torque'])
            if speed != twin.speed_target:
                twin.command_speed(speed)
            if torque != twin.torque_target:
                twin.command_torque(torque)
        except ParameterError as e:
            self.refusal = variable_name(e, tuple(self._changed))
            return self.refusal
        self._changed.clear()
        self.refusal = None
        index = twin.sample_index_at(t + h)
        if index > twin.sample_index:
            samples = twin.advance_samples(index)
            if samples.size:
                self._last, self._stale = samples, set(_OUTPUT_GROUPS)
                if self._accel_names:
                    self._pending.append(samples)
                    self._pending_samples += samples.size
                    if self._pending_samples >= ACCEL_FLUSH:
                        self._respond()
                self._orders()
        # The run's event log is for a replay; the importer has its own record: a run of days
        # must not grow it.
        twin.take_events()
        self.time = t + h
        return None

    def free(self) -> None:
        """Drop the twin, its samples and the accelerometers (FMI's terminate)."""
        self.twin = None
        self.accelerometers = None
        self._last, self._pending, self._pending_samples = None, [], 0
        self._stale.clear()
        self.refusal = 'terminated: a step needs a reset or a new instance'

    def snapshot(self) -> Any:
        """Everything the unit is, for :meth:`restore` (FMI's get FMU state)."""
        return copy.deepcopy((self.twin, self.accelerometers, self.values, self.outputs,
                              self._changed, self.refusal, self.time, self._orders_block,
                              self._last, self._stale, self._pending, self._pending_samples))

    def restore(self, snap: Any) -> None:
        """Be again what :meth:`snapshot` took (FMI's set FMU state); ``snap`` stays usable."""
        (self.twin, self.accelerometers, self.values, self.outputs, self._changed,
         self.refusal, self.time, self._orders_block, self._last, self._stale, self._pending,
         self._pending_samples) = copy.deepcopy(snap)

    # ------------------------------------------------------------------ outputs

    def _out_window(self) -> None:
        regime, a = self.twin.window_summary()
        self.outputs['impact_state'] = int(regime)
        self.outputs['dte_peak_to_peak'] = float(a)

    def _out_kinematics(self) -> None:
        twin, out = self.twin, self.outputs
        speed = twin.pinion_speed
        out['applied_speed'] = speed
        out['applied_torque'] = twin.torque
        out['mesh_frequency'] = twin.scaling.mesh_hz(speed)
        out['resets'] = int(twin.health.resets)

    def _contact(self, dte: float) -> None:
        self.outputs['contact'] = int(MeshPhase.of(dte, self.twin.phys.backlash_half))

    def _orders(self) -> None:
        """The orders, at the first step in each period of ``rates.orders_rate``."""
        twin, out = self.twin, self.outputs
        block = twin.sample_index // self._orders_every
        if block == self._orders_block:
            return
        self._orders_block = block
        orders = twin.order_amplitudes(DTE_ORDERS)
        amp = np.zeros(DTE_ORDERS) if orders is None else orders.amplitude
        defined = 0 if orders is None else int(np.isfinite(amp).sum())
        out['orders_defined'] = defined
        for k in range(1, DTE_ORDERS + 1):
            out[f'dte_order[{k}]'] = float(amp[k - 1]) if k <= defined else 0.0

    def _rest_outputs(self) -> None:
        """The outputs at the start: the static equilibrium's (at rest: no acceleration)."""
        twin, out = self.twin, self.outputs
        s = twin.scaling
        dte = float(twin.state.y[K.Y_LAMBDA] * s.length)
        force = s.k_hm * s.length * s.f_1m(twin.torque)
        out.update(dte=dte, dte_rate=0.0, mesh_force=force,
                   mesh_torque=float(twin.mesh_moment(force)),
                   rotation_te=float(rotation_te(twin.state.y, twin.state.phase, twin.params)
                                     * s.length),
                   mesh_phase=float(twin.state.phase))
        for name, f in zip(BEARING_OUTPUTS, twin.phys.bearing_forces(twin.state.y)):
            out[name] = float(f)
        for name in self._accel_names:
            out[name] = 0.0
        self._contact(dte)
        self._out_window()
        self._out_kinematics()
        self._orders()

    # The outputs of the last sample, a group each, computed at their first read after a
    # step (:data:`_GROUP_OF`); the accelerometers: :meth:`_respond`.

    def _out_dte(self) -> None:
        dte = self._last.last('dte')
        self.outputs['dte'] = dte
        self._contact(dte)

    def _out_dte_rate(self) -> None:
        self.outputs['dte_rate'] = self._last.last('dte_rate')

    def _out_mesh_force(self) -> None:
        force = self._last.last('mesh_force')
        self.outputs['mesh_force'] = force
        self.outputs['mesh_torque'] = float(self.twin.mesh_moment(force))

    def _out_rotation_te(self) -> None:
        self.outputs['rotation_te'] = self._last.last('rotation_te')

    def _out_mesh_phase(self) -> None:
        self.outputs['mesh_phase'] = self._last.last_phase

    def _out_bearing(self) -> None:
        for name, f in zip(BEARING_OUTPUTS, self._last.last_bearing_force()):
            self.outputs[name] = float(f)

    def _respond(self) -> None:
        """Feed the waiting samples to the accelerometers; their outputs: the last sample's."""
        samples = Samples.concat(self._pending)
        self._pending, self._pending_samples = [], 0
        signals = self.accelerometers.respond(samples)[-1]
        for ch, v in zip(self.interface.channels, signals):
            self.outputs[f'accel.{ch.name}'] = float(v)
