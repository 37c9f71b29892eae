"""``gear-dynamics track``: the online tracker over a finished rig bag, as sim_node runs it.

Thin over :func:`gear_dynamics.offline.track.track_bag`: the settings from the parameter file's
``track.*`` (the node's), any flag given wins; prints the alarms as they changed and the last
estimates, or JSON; writes every window to CSV and a plot on request.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
from typing import Any

from gear_dynamics.cli.common import (
    Commands,
    output_path,
    params_file_args,
    params_values,
    progress_bar,
    read_recording,
    UsageError,
)
from gear_dynamics.tracking import TrackSettings

#: Flags that override a ``track.*`` of the parameter file: flag -> parameter.
TRACK_FLAGS = {'track': 'track.parameters', 'window': 'track.window', 'every': 'track.every',
             'skip': 'track.skip', 'drift': 'track.drift', 'warn': 'track.alarm.warn',
             'error': 'track.alarm.error', 'false_alarm_days': 'track.false_alarm_days'}


def register(sub: argparse._SubParsersAction) -> Commands:
    """Add ``track`` to ``sub``; returns name -> the function that runs it."""
    tr = sub.add_parser('track', help="sim_node's online tracker over a finished rig bag: the "
                        'tracked gear parameters with their bands, the detected changes')
    tr.add_argument('file', metavar='RIG_BAG', help='a rosbag2 bag (MCAP or sqlite3) of the '
                    "rig's measured speed, torque and encoders")
    params_file_args(tr, "the node's parameter file: the gear set (the reference), the inputs "
                     '(inputs.*), track.* (the flags below override it)', required=True)
    tr.add_argument('-r', '--remap', dest='remaps', action='append', default=[],
                    metavar='FROM:=TO', help='the ROS way: -r speed_measured:=/drive/joint_states '
                    '-r torque_measured:=/flange/wrench')
    tr.add_argument('--signal', default=None, metavar='encoders:TOPIC[:PINION,GEAR]',
                    help="the rig's two shaft encoders (default: track.signal of the file)")
    tr.add_argument('--track', default=None, metavar='KEYS',
                    help='comma-separated gear.* keys (default: track.parameters, gear.khm1)')
    for flag, unit in (('window', 's'), ('every', 's'), ('skip', 's'), ('drift', '1/sqrt(s)'),
                       ('warn', 'fraction'), ('error', 'fraction'), ('false-alarm-days', 'd')):
        tr.add_argument(f'--{flag}', type=float, default=None, metavar=unit.upper(),
                        help=f'track.{flag.replace("-", "_")} ({unit})' if flag not in
                        ('warn', 'error') else f'track.alarm.{flag} ({unit})')
    tr.add_argument('--csv', metavar='OUT.csv', help='every window: time, each estimate, its '
                    "standard error, change, the window's own estimate, z, the alarm")
    tr.add_argument('--plot', metavar='OUT.png', help='estimates, bands and alarms over time')
    tr.add_argument('--json', action='store_true', help='the result as JSON')
    tr.add_argument('--no-progress', action='store_true')
    return {'track': cmd_track}


def _remaps(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        src, sep, dst = item.partition(':=')
        if not sep or not src.strip() or not dst.strip():
            raise UsageError(f'-r {item!r}: expected FROM:=TO, e.g. speed_measured:=/drive/js')
        out[src.strip()] = dst.strip()
    return out


def settings_of(args: argparse.Namespace, values: dict[str, Any]) -> TrackSettings:
    """The tracker's settings: the file's ``track.*``, the flags given over them."""
    merged = dict(values)
    for flag, key in TRACK_FLAGS.items():
        given = getattr(args, flag, None)
        if given is not None:
            merged[key] = given
    return TrackSettings.from_values(merged)


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def record_dict(r: Any, t0_ns: int) -> dict[str, Any]:
    """A window's record, JSON-ready (SI; times in s from the run's start)."""
    return {'t': (r.end_ns - t0_ns) * 1e-9, 'start': (r.start_ns - t0_ns) * 1e-9,
            'residual': _finite(r.residual), 'points': r.points, 'note': r.note,
            'level': r.level, 'alarms': [a.text(t0_ns) for a in r.alarms],
            'parameters': {n: {'value': float(r.value[j]), 'se': float(r.se[j]),
                               'change': float(r.change[j]), 'change_se': float(r.change_se[j]),
                               'determined': bool(r.determined[j]),
                               'window_value': _finite(r.window_value[j]),
                               'window_se': _finite(r.window_se[j]), 'z': _finite(r.z[j]),
                               'found': bool(r.found[j])}
                           for j, n in enumerate(r.names)}}


def cmd_track(args: argparse.Namespace) -> int:
    """Run ``track``: the tracker over the bag; the alarms, the last estimates; CSV, plot."""
    from gear_dynamics.offline.plots import plot_track
    from gear_dynamics.offline.rig_inputs import input_topics
    from gear_dynamics.offline.track import track_bag
    values = params_values(args)
    signal = args.signal or str(values.get('track.signal', '')).strip()
    if not signal:
        raise UsageError("--signal encoders:TOPIC[:PINION,GEAR]: the rig's encoders (or "
                         'track.signal in the parameter file)')
    settings = settings_of(args, values)
    output_path(args.csv)
    output_path(args.plot, 'plot')
    # Only the measured inputs decoded at once; the encoders are streamed, a rig's other
    # topics (10 kHz accelerometers) not read.
    remaps = _remaps(args.remaps)
    rec = read_recording(args.file, set(input_topics(values, remaps).values()))
    spans = [c.last_ns - c.first_ns for c in rec.counts.values() if c.count]
    bar, update = progress_bar(max(1, int(max(spans, default=0) * 1e-9)),
                               not args.no_progress, unit='s')
    try:
        result = track_bag(rec, values, settings, signal, remaps, update)
    finally:
        if bar is not None:
            bar.close()
    t0 = result.t0_ns
    if args.csv:
        _write_csv(result, args.csv)
    if args.plot:
        plot_track(result, args.plot)
    if args.json:
        print(json.dumps({'settings': {'parameters': list(settings.names),
                                       'window': settings.window, 'every': settings.every,
                                       'threshold': settings.threshold},
                          'seconds': result.seconds, 'notes': result.notes,
                          'alarm_changes': [{'t': t, 'line': line}
                                            for t, line in result.alarm_changes()],
                          'records': [record_dict(r, t0) for r in result.records]}))
        return 0
    print(f'{args.file}: {len(result.records)} windows of {settings.window:g} s every '
          f'{settings.every:g} s over {result.seconds:.1f} s; detector threshold '
          f'{settings.threshold:.1f} standard errors (one false detection in '
          f'{settings.false_alarm_days:g} days)')
    for t, line in result.alarm_changes():
        print(f'  {t:8.1f} s  {line}')
    if not result.alarm_changes():
        print('  no change detected')
    last = result.records[-1] if result.records else None
    if last is not None:
        for j, name in enumerate(last.names):
            held = sum(not r.determined[j] for r in result.records)
            print(f'  {name}: {last.value[j]:.6g} +- {last.se[j]:.2g} '
                  f'({100 * last.change[j]:+.2f} % +- {100 * last.change_se[j]:.2f} % from the '
                  f'file), held in {held} of {len(result.records)} windows')
    # Each kind of note once, with how many windows said it (its figures left out).
    kinds: dict[str, int] = {}
    for r in result.records:
        if r.note:
            kind = re.sub(r'\s*\([^)]*\)', '', r.note)
            kinds[kind] = kinds.get(kind, 0) + 1
    for note in result.notes:
        print(f'  note: {note}')
    for kind, n in kinds.items():
        print(f'  note ({n} windows): {kind}')
    written = [f'{path}: written' for path in (args.csv, args.plot) if path]
    if written:
        print(', '.join(written) + ' (the records of the windows; the estimates, their bands and '
              'the alarms)')
    return 0


def _write_csv(result: Any, path: str) -> None:
    names = result.settings.names
    cols = ['t_s', 'residual', 'points', 'level']
    for n in names:
        cols += [f'{n}', f'{n}.se', f'{n}.change', f'{n}.window', f'{n}.window_se', f'{n}.z',
                 f'{n}.determined', f'{n}.found']
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(cols + ['note'])
        for r in result.records:
            row = [f'{(r.end_ns - result.t0_ns) * 1e-9:.6f}', r.residual, r.points, r.level]
            for j in range(len(names)):
                row += [r.value[j], r.se[j], r.change[j], r.window_value[j], r.window_se[j],
                        r.z[j], int(r.determined[j]), int(r.found[j])]
            w.writerow(row + [r.note])
