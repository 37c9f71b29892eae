"""What the benchmarks share: ending the processes they start, a probe beside a node, fits."""

from __future__ import annotations

import subprocess
import time


def end_process(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """SIGTERM, then SIGKILL if it has not exited within ``timeout`` s; always reaped."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class Probe:
    """A probe node in its own context (ROS domain ``domain``) beside processes under test.

    It takes ``/diagnostics``; :meth:`spin_for` spins it, :meth:`close` ends the processes
    (SIGINT, then :func:`end_process`) and the probe, whatever happened.
    """

    def __init__(self, domain: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('bench_probe', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.diagnostics: list = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                      10)

    def spin_for(self, seconds: float) -> None:
        """Spin the probe for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self, processes: list) -> None:
        """SIGINT each process and reap it (killed after 20 s), then end the probe."""
        try:
            for p in processes:
                p.send_signal(2)
                end_process(p, 20)
        finally:
            self.executor.shutdown()
            self.node.destroy_node()
            self._rclpy.shutdown(context=self.ctx)


def status_values(arr, suffix: str) -> tuple:  # noqa: ANN001
    """({key: value}, status) of the status whose name ends in ``suffix`` ({}, None if none)."""
    s = [s for s in arr.status if s.name.endswith(suffix)]
    return ({kv.key: kv.value for kv in s[0].values}, s[0]) if s else ({}, None)


def missed_between(first, last) -> int:  # noqa: ANN001
    """The node's missed tick deadlines between two of its /diagnostics arrays."""
    return (int(status_values(last, 'gear model')[0]['missed_deadlines'])
            - int(status_values(first, 'gear model')[0]['missed_deadlines']))


def stage_timer(print_line=print):  # noqa: ANN001, ANN201
    """A progress callback that prints each line with the seconds since the previous one."""
    import time
    last = [time.perf_counter()]

    def progress(line: str) -> None:
        now = time.perf_counter()
        print_line(f'  {now - last[0]:6.1f} s  {line}')
        last[0] = now

    return progress


def print_fit(result, hidden) -> None:  # noqa: ANN001
    """Each fitted parameter's error against the hidden gear set, with its standard error."""
    from gear_dynamics.offline import calibrate as cal
    for p in result.parameters:
        true = cal.value_of(hidden, p.key.removeprefix('gear.'))
        err = 'not determined' if p.value is None else (
            f'error {100 * (p.value / true - 1):+.4f} %, '
            f'standard error {100 * p.rel_std_error:.3g} %')
        print(f'  {p.key:<20} {err}')


def package_tree(default: str) -> str:
    """The package tree a benchmark times: ``--tree DIR`` on its command line, else default.

    Read before the package is imported (``sys.path.insert(0, package_tree(ROOT))``).
    """
    import os
    import sys
    if '--tree' in sys.argv:
        return os.path.abspath(sys.argv[sys.argv.index('--tree') + 1])
    return default


def total_against(script: str, tree: str, args: list) -> tuple:  # noqa: ANN001
    """Run the benchmark ``script`` on the package ``tree``, in a process of its own.

    Returns its output and the seconds of its ``total N s`` line: the other side of a ratio
    measured one after the other on the same data.
    """
    import re
    import subprocess
    import sys
    out = subprocess.run([sys.executable, script, '--tree', tree, *map(str, args)],
                         capture_output=True, text=True, check=True).stdout
    return out, float(re.search(r'^total ([0-9.]+) s', out, re.M).group(1))


def jacobians(args) -> list:  # noqa: ANN001
    """The Jacobians a calibration benchmark fits with: ``--jacobian``, then with
    ``--both-jacobians`` the other."""
    other = {'exact': 'differences', 'differences': 'exact'}[args.jacobian]
    return [args.jacobian] + ([other] if args.both_jacobians else [])


def print_jacobian_ratio(totals: dict) -> None:
    """The ratio of the two fits' totals, when both Jacobians were timed (same process, data)."""
    if len(totals) == 2:
        print(f"ratio: differences take {totals['differences'] / totals['exact']:.2f}x the "
              f"time of exact sensitivities ({totals['differences']:.1f} s against "
              f"{totals['exact']:.1f} s, the same data, one after the other)")


def one_model_run(problem, keys, base) -> float:  # noqa: ANN001
    """Seconds of one model run over a fit problem at ``base`` (a first run warms the caches)."""
    import time

    import numpy as np

    from gear_dynamics.offline import calibrate as cal
    x0 = np.log([cal.value_of(base, k) for k in keys])
    problem.signal(x0)
    t = time.perf_counter()
    problem.signal(x0)
    return time.perf_counter() - t


def fits(problem, args, hidden, target: str, setup: float = 0.0,  # noqa: ANN001
         one: float | None = None, **options) -> float:
    """Calibrate with each of :func:`jacobians` (and each ``--search``), print each total and
    fit; the chosen total.

    ``setup`` (s) counts in each total (what the fit needs before it starts); ``one`` (s, one
    model run) converts the runs into single-core model time.
    """
    import time

    from gear_dynamics.offline import calibrate as cal
    searches = ('fallback', 'first') if args.search == 'both' else (args.search,)
    by_search = {}
    for search in searches:
        totals = {}
        for jacobian in jacobians(args):
            t = time.perf_counter()
            print(f'# jacobian: {jacobian}, search: {search}')
            result = cal.calibrate(problem, workers=args.workers, progress=stage_timer(),
                                   jacobian=jacobian, search=search, **options)
            total = totals[jacobian] = time.perf_counter() - t + setup
            model = '' if one is None else f' = {result.evaluations * one:.0f} s of ' \
                'single-core model time'
            print(f'total {total:.1f} s ({target}), {result.evaluations} model runs{model}')
            print_fit(result, hidden)
        print_jacobian_ratio(totals)
        by_search[search] = totals[args.jacobian]
    if len(by_search) == 2:
        print(f"ratio: search 'first' takes {by_search['first'] / by_search['fallback']:.2f}x "
              f"the time of 'fallback' ({by_search['first']:.1f} s against "
              f"{by_search['fallback']:.1f} s, the same data, one after the other)")
    return by_search[searches[0]]


def print_against(script: str, args, total: float, data: str,  # noqa: ANN001
                  extra: list) -> None:
    """With ``--against DIR``: the same benchmark on that tree right after, and the ratio."""
    if not args.against:
        return
    other, before = total_against(script, args.against, extra)
    print(other, end='')
    print(f'ratio: {args.against} takes {before / total:.2f}x the time of this tree '
          f'({before:.1f} s against {total:.1f} s, {data}, one after the other)')


def fit_args(ap, root: str, data: str) -> None:  # noqa: ANN001
    """The options every calibration benchmark takes: the tree, the Jacobians, ``--against``.

    ``data`` names what is fitted again (``recording``, ``bag``) in their help.
    """
    ap.add_argument('--workers', type=int, default=2, help='worker processes of the fit')
    ap.add_argument('--tree', default=package_tree(root), help='the package tree to time')
    ap.add_argument('--jacobian', choices=('exact', 'differences'), default='exact',
                    help="the time domain's Jacobians (calibrate's jacobian)")
    ap.add_argument('--both-jacobians', action='store_true',
                    help=f'then the same {data} with the other Jacobian, in this process')
    ap.add_argument('--against', metavar='DIR', help=f'then the same {data} with this tree')
    ap.add_argument('--search', choices=('fallback', 'first', 'both'), default='fallback',
                    help="when calibrate's global stage runs (its default: fallback, only where "
                    'the least squares from the start do not explain the signal); both: each, '
                    'one after the other, and the ratio of the totals')
