#!/usr/bin/env python3
"""The tracker over 20 seeds of rig bags: detection delays, tracking, false alarms, speed.

Every bag is written by rosbags' Writer from a twin whose gear pair changes (``test/
track_runs.py``: measured speed and torque at 1 kHz with 20 us of stamp jitter and noise,
two 2^20-count encoders with 20 nm of noise at 10 kHz in batches), and tracked by
``track_bag`` (what ``gear-dynamics track`` and the live node compute) for gear.khm1 and
gear.ch at the defaults (0.5 s windows every 0.5 s):

* ``step``: 30 s at 350 rad/s (+-3 % wobble), khm1 10 % down at a uniform random time in
  [8, 22] s: the delay from the step to the first WARN or ERROR naming khm1 (the window's end,
  when it is computed), the estimate 5 s after the step against the truth in its standard
  errors, any alarm before the step or naming ch;
* ``drift``: ``--drift-s`` s with khm1 drifting 1 % a minute and ch 5 % a minute from the
  start, the alarm level set to ``--drift-warn`` (a configured level): the share of windows
  whose estimate is within 2 standard errors of the truth (after the first 10 s), and each
  parameter's alarm time against when its truth passed the level;
* ``healthy``: ``--healthy-s`` s of operating changes (``track_runs.operating_changes``: speed
  ramps 350 -> 420 -> 314.16 rad/s, a torque reversal into back contact and back, the
  default set's period-6 response at 3000 rpm, the load halved and back): alarms (must be 0),
  detections (CUSUM finds; the threshold's false-detection rate), the windows' z's spread;
* ``speed``: one bag of 60 s tracked for 1 and for 4 parameters (khm1, ch, e_r[0],
  khm2), as real-time factors: ``gear-dynamics track`` run in this process (its reading,
  the twin's events, the tracker; not the interpreter's start), fastest of 3; ``track_bag``
  of the bag read whole, the twin following the inputs in its thread (the default) and run
  first, alternated, fastest of 3 each; and of the tracker alone (the second, less reading
  and the follower).

Per-seed results are kept in ``--cache`` (JSON), so a run can be stopped and continued.

Usage: bench/bench_track.py [--seeds 20] [--scenarios step,drift,healthy,speed]
       [--workers 2] [--healthy-s 600] [--drift-s 240] [--drift-warn 0.025]
       bench/bench_track.py --figure docs/figures/tracking.png   (the README's figure)
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
import pathlib
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))

import numpy as np  # noqa: E402

KEYS = ('gear.khm1', 'gear.ch')


def _track(run, keys=KEYS, follower_thread=True, **settings):
    import track_runs as TR

    from gear_dynamics import bag
    from gear_dynamics.offline.track import track_bag
    from gear_dynamics.settings import params_file
    from gear_dynamics.tracking import TrackSettings
    return track_bag(bag.read(run.bag), params_file.load(run.params),
                     TrackSettings(tuple(keys), **settings), TR.SIGNAL, TR.REMAPS,
                     follower_thread=follower_thread)


def _t(res, r):
    return (r.end_ns - res.t0_ns) * 1e-9


def step_case(seed: int) -> dict:
    import track_runs as TR

    from gear_dynamics.model.params import PhysicalParams
    rng = np.random.default_rng(1000 + seed)
    at = float(rng.uniform(8.0, 22.0))
    with tempfile.TemporaryDirectory() as d:
        run = TR.rig_track_run(pathlib.Path(d), 30.0, seed=seed,
                               schedule=TR.step_schedule('khm1', at, 0.9))
        res = _track(run)
    first = next((r for r in res.records if any(a.name == 'gear.khm1' for a in r.alarms)), None)
    later = next(r for r in res.records if _t(res, r) >= at + 5.0)
    truth = 0.9 * PhysicalParams().khm1
    return {'seed': seed, 'at': at, 'delay': _t(res, first) - at if first else None,
            'error_se': float(abs(later.value[0] - truth) / later.se[0]),
            'alarms_before': sum(bool(r.alarms) for r in res.records if _t(res, r) < at),
            'ch_alarms': sum(any(a.name == 'gear.ch' for a in r.alarms) for r in res.records)}


def drift_case(seed: int, seconds: float, warn: float) -> dict:
    import track_runs as TR
    rates = {'khm1': 0.01, 'ch': 0.05}
    with tempfile.TemporaryDirectory() as d:
        run = TR.rig_track_run(pathlib.Path(d), seconds, seed=seed,
                               schedule=TR.drift_schedule(rates))
        res = _track(run, warn=warn, error=max(0.1, 2 * warn))
    inside, total = {k: 0 for k in KEYS}, {k: 0 for k in KEYS}
    alarm_at = {}
    for r in res.records:
        t = _t(res, r)
        for j, name in enumerate(r.names):
            key = name.removeprefix('gear.')
            truth = 1 + rates[key] * t / 60.0
            if t >= 10.0 and r.determined[j]:
                total[name] += 1
                inside[name] += abs((1 + r.change[j]) - truth) <= 2 * r.change_se[j]
            if name not in alarm_at and any(a.name == name for a in r.alarms):
                alarm_at[name] = t
    passes = {f'gear.{k}': 60.0 * warn / rate for k, rate in rates.items()}
    return {'seed': seed, 'inside': {k: inside[k] / max(1, total[k]) for k in KEYS},
            'alarm_at': alarm_at, 'passes_at': passes}


def healthy_case(seed: int, seconds: float) -> dict:
    import track_runs as TR
    with tempfile.TemporaryDirectory() as d:
        run = TR.rig_track_run(pathlib.Path(d), seconds, seed=seed,
                               profile=TR.operating_changes(seconds))
        res = _track(run)
    z = np.array([r.z for r in res.records])
    det = np.array([r.determined for r in res.records])
    found = np.array([r.found for r in res.records])
    starts = int(np.sum(found[1:] & ~found[:-1])) + int(found[0].sum()) if len(found) else 0
    held = {}
    for r in res.records:
        if r.note:
            kind = r.note.split('(')[0].split(':')[0].strip()
            held[kind] = held.get(kind, 0) + 1
    return {'seed': seed, 'alarms': sum(bool(r.alarms) for r in res.records),
            'detections': starts, 'windows': len(res.records),
            'z_std': [float(np.std(z[det[:, j], j])) for j in range(z.shape[1])],
            'z_max': [float(np.max(np.abs(z[det[:, j], j]))) for j in range(z.shape[1])],
            'held': held}


def speed_case() -> dict:
    import track_runs as TR

    from gear_dynamics import bag
    from gear_dynamics.offline.twin import rig_run
    from gear_dynamics.settings import params_file
    out = {}
    with tempfile.TemporaryDirectory() as d:
        run = TR.rig_track_run(pathlib.Path(d), 60.0, seed=3,
                               profile=TR.operating_changes(60.0))
        bases = []
        for _ in range(3):          # the first loads the compiled kernels: fastest of 3
            t = time.perf_counter()
            rig_run(bag.read(run.bag), params_file.load(run.params), TR.REMAPS)
            bases.append(time.perf_counter() - t)
        base = min(bases)
        for label, keys in (('1', KEYS[:1]), ('4', KEYS + ('gear.e_r[0]', 'gear.khm2'))):
            # The follower in its thread (the default) and run first, alternated: fastest of 3.
            times: dict[bool, list[float]] = {True: [], False: []}
            for _ in range(3):
                for ahead in (True, False):
                    t = time.perf_counter()
                    res = _track(run, keys, follower_thread=ahead)
                    times[ahead].append(time.perf_counter() - t)
            whole, first = min(times[True]), min(times[False])
            command = min(_command(run, keys) for _ in range(3))
            out[label] = {'whole_x': res.seconds / whole, 'first_x': res.seconds / first,
                          'tracker_x': res.seconds / max(1e-9, first - base),
                          'command_x': res.seconds / command}
    out['read_and_events_s'] = base
    return out


def _command(run, keys) -> float:
    """Wall seconds of ``gear-dynamics track`` on the bag in this process (what a user runs,
    less the interpreter's start and the imports): it reads the inputs at once, streams the
    encoders, and keeps the bag's messages out of the collector's scans."""
    import contextlib
    import io

    import track_runs as TR

    from gear_dynamics.cli.app import main
    argv = ['track', str(run.bag), '--params-file', str(run.params), '--signal', TR.SIGNAL,
            '--track', ','.join(keys), '--no-progress']
    for k, v in TR.REMAPS.items():
        argv += ['-r', f'{k}:={v}']
    out = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stdout(out):
        rc = main(argv)
    elapsed = time.perf_counter() - t
    if rc != 0:
        raise RuntimeError(f'track exited {rc}: {out.getvalue()}')
    return elapsed


def figure(path: str) -> None:
    """The README's figure: 60 s, khm1 10 % down at 20 s, ch drifting 5 % a minute from 30 s."""
    import track_runs as TR

    from gear_dynamics.offline.plots import plot_track

    def schedule(t):
        return {'khm1': 0.9 if t >= 20.0 else 1.0,
                'ch': 1.0 + 0.05 * max(0.0, t - 30.0) / 60.0}
    with tempfile.TemporaryDirectory() as d:
        run = TR.rig_track_run(pathlib.Path(d), 60.0, seed=5, schedule=schedule)
        res = _track(run)
    truth = {f'gear.{k}': (run.t, v / v[0] - 1.0) for k, v in run.truth.items()}
    plot_track(res, path, truth)
    print(f'{path}: ' + '; '.join(f'{t:.1f} s {line}' for t, line in res.alarm_changes()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--scenarios', default='step,drift,healthy,speed')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--healthy-s', type=float, default=600.0)
    ap.add_argument('--drift-s', type=float, default=240.0)
    ap.add_argument('--drift-warn', type=float, default=0.025)
    ap.add_argument('--cache', default=os.path.join(tempfile.gettempdir(),
                                                    'bench_track.json'))
    ap.add_argument('--figure', metavar='OUT.png', help="only the README's figure")
    args = ap.parse_args()
    from gear_dynamics.realtime import compile_kernels
    compile_kernels()
    if args.figure:
        figure(args.figure)
        return 0
    cache = json.loads(pathlib.Path(args.cache).read_text()) \
        if os.path.exists(args.cache) else {}

    def save():
        pathlib.Path(args.cache).write_text(json.dumps(cache))

    scenarios = args.scenarios.split(',')
    jobs = {'step': lambda s: (step_case, (s,)),
            'drift': lambda s: (drift_case, (s, args.drift_s, args.drift_warn)),
            'healthy': lambda s: (healthy_case, (s, args.healthy_s))}
    with ProcessPoolExecutor(args.workers) as pool:
        for name in scenarios:
            if name not in jobs:
                continue
            done = cache.setdefault(name, {})
            todo = [s for s in range(args.seeds) if str(s) not in done]
            futures = {s: pool.submit(*(lambda f, a: (f, *a))(*jobs[name](s))) for s in todo}
            for s, fut in futures.items():
                done[str(s)] = fut.result()
                save()
                print(f'  {name} seed {s}: {done[str(s)]}', flush=True)
    if 'speed' in scenarios and 'speed' not in cache:
        cache['speed'] = speed_case()
        save()
    host = f'{os.uname().nodename}, {os.cpu_count()} cores'
    print(f'# {host}; gear.khm1 and gear.ch tracked, 0.5 s windows every 0.5 s')
    if 'step' in cache:
        rs = list(cache['step'].values())
        delays = [r['delay'] for r in rs if r['delay'] is not None]
        print(f"step (10 % khm1, {len(rs)} seeds): detected {len(delays)}/{len(rs)}; delay "
              f"median {statistics.median(delays):.2f} s, 95th percentile "
              f"{np.percentile(delays, 95):.2f} s, max {max(delays):.2f} s; 5 s after: "
              f"within 2 se in {sum(r['error_se'] <= 2 for r in rs)}/{len(rs)} (median "
              f"{statistics.median(r['error_se'] for r in rs):.2f} se); alarms before the step "
              f"{sum(r['alarms_before'] for r in rs)}, naming ch "
              f"{sum(r['ch_alarms'] for r in rs)}")
    if 'drift' in cache:
        rs = list(cache['drift'].values())
        for name in KEYS:
            inside = [r['inside'][name] for r in rs]
            lags = [r['alarm_at'][name] - r['passes_at'][name] for r in rs
                    if name in r['alarm_at']]
            print(f'drift ({name}, {len(rs)} seeds, level {args.drift_warn:g}): within 2 se in '
                  f'{100 * statistics.median(inside):.1f} % of the windows (median; worst '
                  f'{100 * min(inside):.1f} %); alarm raised in {len(lags)}/{len(rs)}, '
                  + (f'{statistics.median(lags):+.1f} s (median) from the truth passing the '
                     f'level (min {min(lags):+.1f}, max {max(lags):+.1f})' if lags else ''))
    if 'healthy' in cache:
        rs = list(cache['healthy'].values())
        z_std = np.array([r['z_std'] for r in rs])
        print(f"healthy ({len(rs)} seeds of {args.healthy_s:g} s with operating changes): "
              f"alarms {sum(r['alarms'] for r in rs)}, detections "
              f"{sum(r['detections'] for r in rs)} in {sum(r['windows'] for r in rs)} windows; "
              f"z std median {np.median(z_std, axis=0).round(2).tolist()} "
              f"(max {z_std.max(axis=0).round(2).tolist()})")
        held: dict[str, int] = {}
        for r in rs:
            for k, v in r['held'].items():
                held[k] = held.get(k, 0) + v
        print(f'  windows held, by why: {held}')
    if 'speed' in cache:
        sp = cache['speed']
        for n in ('1', '4'):
            print(f"speed (60 s bag), {n} parameter(s): the command (in this process) "
                  f"{sp[n].get('command_x', float('nan')):.1f}x real time; track_bag of the bag "
                  f"read whole {sp[n]['whole_x']:.1f}x, the follower run first "
                  f"{sp[n].get('first_x', float('nan')):.1f}x (the tracker alone "
                  f"{sp[n]['tracker_x']:.1f}x)")
        print(f"  reading the bag and the twin's events: {sp['read_and_events_s']:.1f} s")
    return 0


if __name__ == '__main__':
    sys.exit(main())
