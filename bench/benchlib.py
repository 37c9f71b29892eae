"""What the benchmarks share: ending the processes they start."""

from __future__ import annotations

import subprocess


def end_process(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """SIGTERM, then SIGKILL if it has not exited within ``timeout`` s; always reaped."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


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
