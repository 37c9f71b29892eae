"""Condition indicators of a rig's own accelerometer on its own tachometer: speed and memory.

A rig bag written by rosbags' Writer (MCAP): one accelerometer at 50 kHz in batches of 10 ms
(``sensor_msgs/PointCloud2``, the node's layout), a 10-per-rev tachometer of the pinion as one
``sensor_msgs/TimeReference`` a pulse with 2 us of jitter, the pinion at 350 rad/s drifting
+-3 %. The signal is synthetic (mesh harmonics, a tooth's modulation, noise: what costs is the
reading and the averaging, not the values), written in chunks so that an hour fits.

``gear-dynamics condition BAG --signal accel:/rig/daq.housing --angle tach:/rig/tach:10
--json`` runs in a process of its own for each length: its wall time, the real-time factor
(recorded seconds per second of analysis), and its peak RSS (``getrusage`` of the child). The
slope between the two lengths is the cost per recorded second without the start-up.

    python bench/bench_rig_condition.py                 # 60 s and 600 s
    python bench/bench_rig_condition.py --seconds 60 3600
    python bench/bench_rig_condition.py --tsa           # the TSA's resampling, side by side
    python bench/bench_rig_condition.py --fit           # the tachometer's fit, side by side

``--tsa``: the time-synchronous average of a known shaft signal (two mesh harmonics and a
tooth's bump, the speed rising 20 % over the run) at 10 to 40 samples a mesh period, by the
compiled Hermite pass the package uses and by scipy's not-a-knot cubic spline (what it used
before), each against the exact signal: the largest error, and the time of each, interleaved.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE_FILE = os.path.abspath(__file__)
HERE = os.path.dirname(HERE_FILE)
sys.path.insert(0, os.path.dirname(HERE))
RATE = 50_000.0
SPEED = 350.0
PER_REV = 10
Z1 = 36
CHUNK_S = 10.0
BATCH = 500
T0 = 1_700_000_000_000_000_000


def _angle(t: np.ndarray) -> np.ndarray:
    """The pinion's angle, rad: 350 rad/s drifting +-3 % over 8 s."""
    w = 2 * np.pi / 8.0
    return SPEED * t + 0.03 * SPEED / w * (1 - np.cos(w * t))


def write_bag(path: pathlib.Path, seconds: float) -> None:
    """The rig bag of ``seconds`` (see the module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    rng = np.random.default_rng(1)
    fields = [T['sensor_msgs/msg/PointField'](name=n, offset=8 * i, datatype=8, count=1)
              for i, n in enumerate(('t', 'housing'))]

    def header(t):
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=int(t) // 10**9, nanosec=int(t) % 10**9), frame_id='rig')

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        daq = w.add_connection('/rig/daq', 'sensor_msgs/msg/PointCloud2', typestore=store)
        tach = w.add_connection('/rig/tach', 'sensor_msgs/msg/TimeReference', typestore=store)
        n_chunk = int(CHUNK_S * RATE)
        k_next = 1
        for start in range(0, int(seconds * RATE), n_chunk):
            t = (start + np.arange(n_chunk)) / RATE
            theta = _angle(t)
            phi = Z1 * theta
            tooth = np.exp(-0.5 * ((np.mod(theta, 2 * np.pi) - 1.2) / 0.08) ** 2)
            x = (100 * np.cos(phi) + 20 * np.cos(2 * phi + 0.3)) * (1 + 0.2 * tooth) \
                + 2.0 * rng.standard_normal(t.size)
            t_ns = T0 + np.round(t * 1e9).astype(np.int64)
            k = np.arange(k_next, int(theta[-1] / (2 * np.pi / PER_REV)) + 1)
            pulses = np.interp(2 * np.pi * k / PER_REV, theta, t)
            k_next = int(k[-1]) + 1 if k.size else k_next
            p_ns = T0 + np.round((pulses + rng.normal(0, 2e-6, pulses.size)) * 1e9).astype(
                np.int64)
            events = []
            for i in range(0, t.size, BATCH):
                b = t_ns[i:i + BATCH]
                pts = np.empty((b.size, 2), '<f8')
                pts[:, 0] = (b - b[0]) * 1e-9
                pts[:, 1] = x[i:i + BATCH]
                cloud = T['sensor_msgs/msg/PointCloud2'](
                    header=header(b[0]), height=1, width=b.size, fields=fields,
                    is_bigendian=False, point_step=16, row_step=16 * b.size,
                    data=np.frombuffer(pts.tobytes(), np.uint8), is_dense=True)
                events.append((int(b[-1]) + 100_000, daq,
                               store.serialize_cdr(cloud, 'sensor_msgs/msg/PointCloud2')))
            for p in p_ns:
                stamp = T['builtin_interfaces/msg/Time'](sec=int(p) // 10**9,
                                                         nanosec=int(p) % 10**9)
                events.append((int(p) + 150_000, tach, store.serialize_cdr(
                    T['sensor_msgs/msg/TimeReference'](header=header(p), time_ref=stamp,
                                                       source='tach'),
                    'sensor_msgs/msg/TimeReference')))
            events.sort(key=lambda e: e[0])
            for log, conn, data in events:
                w.write(conn, log, data)


def analyse(path: pathlib.Path) -> tuple[float, float, dict]:
    """(wall s, peak RSS MB, the section) of ``condition`` on the bag, in its own process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, '-m', 'gear_dynamics', 'condition', str(path), '--signal',
         'accel:/rig/daq.housing', '--angle', f'tach:/rig/tach:{PER_REV}', '--json'],
        capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    import json
    return wall, max(peak, before) / 1024.0, json.loads(out.stdout)[0]


def _spline_tsa(angle: np.ndarray, x: np.ndarray, z: int) -> np.ndarray:
    """The TSA by scipy's not-a-knot cubic spline over the same revolutions as the package's."""
    import math

    from scipy.interpolate import CubicSpline

    from gear_dynamics.dsp.condition import POINTS_PER_TOOTH, SPLINE_MARGIN
    n = POINTS_PER_TOOTH * z
    first = math.ceil(angle[SPLINE_MARGIN - 1] / (2 * np.pi))
    last = math.floor(angle[-SPLINE_MARGIN] / (2 * np.pi))
    grid = 2 * np.pi * (first + np.arange((last - first) * n) / n)
    return CubicSpline(angle, x)(grid).reshape(-1, n).mean(axis=0)


def tsa_side_by_side(rounds: int = 5) -> None:
    """The package's TSA against scipy's cubic spline: accuracy and time (``--tsa``)."""
    from gear_dynamics.dsp.condition import POINTS_PER_TOOTH, synchronous_average
    z = 36
    theta = 2 * np.pi * np.arange(POINTS_PER_TOOTH * z) / (POINTS_PER_TOOTH * z)

    def signal(a):
        return (np.cos(z * a) + 0.3 * np.cos(2 * z * a + 0.2)
                + 0.05 * np.exp(-(((a % (2 * np.pi)) - 1.0) / 0.05) ** 2))

    synchronous_average(np.linspace(0, 30, 1000), np.zeros(1000), z)     # compiled first
    print('samples a mesh period | largest error: Hermite pass, spline | time: Hermite, '
          'spline (best of rounds) | spline / Hermite')
    for per_mesh in (10, 20, 40):
        t = np.arange(0.0, 4.0, 1.0 / (per_mesh * z * 55.0))
        angle = 2 * np.pi * (55.0 * t + 1.25 * t ** 2) + 0.3      # 55 -> 65 rev/s
        x = signal(angle)
        times = {'hermite': [], 'spline': []}
        for _ in range(rounds):                          # interleaved: the same machine state
            t0 = time.perf_counter()
            ours, _ = synchronous_average(angle, x, z)
            t1 = time.perf_counter()
            theirs = _spline_tsa(angle, x, z)
            t2 = time.perf_counter()
            times['hermite'].append(t1 - t0)
            times['spline'].append(t2 - t1)
        h, s = min(times['hermite']), min(times['spline'])
        print(f'{per_mesh:21d} | {np.abs(ours - signal(theta)).max():.2e}, '
              f'{np.abs(theirs - signal(theta)).max():.2e} | {h * 1e3:.1f} ms, '
              f'{s * 1e3:.1f} ms ({t.size} samples) | {s / h:.1f}x')


def fit_side_by_side() -> None:
    """A healthy pair's SER from its tachometer, exact three-pulse fit against the default.

    The as-manufactured healthy rig run of ``test/rig_runs.py`` (350 rad/s, 1 s ramp, 8 s), its
    housing accelerometer averaged on the twin's own angle and on the angle of its 10-per-rev
    tachometer without and with 2 us of jitter, fitted through three pulses (Fyfe & Munck) or
    over four revolutions (the default): ``--fit``.
    """
    sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'test'))
    from rig_runs import jittered, PER_REV, rig_run

    from gear_dynamics.dsp.angle import clean_pulses, default_fit, ShaftAngle, TWO_PI
    from gear_dynamics.dsp.condition import ShaftAverages
    run = rig_run(0.0, seconds=8.0)
    z = run.phys.geometry.teeth

    def ser(phase, keep):
        avg = ShaftAverages(z)
        avg.feed(phase, run.accel[keep])
        return avg.indicators(run.phys.faults.contact_ratio)['pinion'].ser
    keep = (run.t_ns > run.t_ns[0] + int(1.3e9)) & (run.t_ns < run.pulses_ns[-30])
    zero = TWO_PI * run.pulse_number[0] / PER_REV
    own = ser(z['pinion'] * (run.phase[keep] / z['pinion'] - zero), keep)
    print(f"healthy pinion SER on the twin's own angle: {own:.3g}")
    for jitter in (0.0, 2e-6):
        pulses = clean_pulses(jittered(run.pulses_ns, jitter) if jitter else run.pulses_ns,
                              PER_REV)
        for fit in (3, default_fit(PER_REV)):
            angle = ShaftAngle.from_pulses(pulses, fit=fit)
            got = ser(z['pinion'] * angle.at(run.t_ns[keep]), keep)
            print(f'  tachometer, {jitter * 1e6:g} us jitter, fit over {fit:2d} pulses: SER '
                  f'{got:.3g} ({got / own:.2f}x)')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, nargs='+', default=[60.0, 600.0])
    ap.add_argument('--keep', metavar='DIR', help='write the bags here and keep them')
    ap.add_argument('--tsa', action='store_true', help='only the TSA side by side')
    ap.add_argument('--fit', action='store_true', help="only the tachometer's fit side by side")
    args = ap.parse_args()
    if args.tsa:
        tsa_side_by_side()
        return
    if args.fit:
        fit_side_by_side()
        return
    root = pathlib.Path(args.keep or tempfile.mkdtemp(prefix='bench_rig_condition_'))
    print(f'machine: {os.cpu_count()} cores; {RATE / 1e3:g} kHz, {PER_REV} pulses a revolution')
    rows = []
    try:
        for seconds in args.seconds:
            bag = root / f'rig_{int(seconds)}s'
            if not bag.exists():
                t0 = time.perf_counter()
                write_bag(bag, seconds)
                print(f'  wrote {seconds:g} s in {time.perf_counter() - t0:.1f} s '
                      f'({sum(f.stat().st_size for f in bag.iterdir()) / 1e6:.0f} MB)')
            wall, peak, s = analyse(bag)
            rows.append((seconds, wall, peak))
            print(f'{seconds:8.0f} s recorded: {wall:7.1f} s  {seconds / wall:6.1f}x real time'
                  f'  peak RSS {peak:6.0f} MB  SER {s["pinion"]["ser"]:.4g}  revolutions '
                  f'{s["pinion"]["revolutions"]}')
        if len(rows) > 1:
            (s0, w0, m0), (s1, w1, m1) = rows[0], rows[-1]
            slope = (w1 - w0) / (s1 - s0)
            print(f'slope: {slope * 1e3:.2f} ms per recorded second = {1 / slope:.1f}x real time;'
                  f' peak RSS {m0:.0f} -> {m1:.0f} MB ({m1 / m0:.2f}x for {s1 / s0:.0f}x '
                  'the length)')
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == '__main__':
    main()
