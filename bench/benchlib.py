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
