"""The one place that decides whether kernels are compiled.

Set ``GEAR_DYNAMICS_NO_JIT=1`` to run every kernel as plain Python: slow, but debuggers, coverage
and tracebacks then see the kernel code. Compiled kernels are cached on disk (numba's
``cache=True``) so a second process does not compile them again.

:func:`kernel` compiles without numba's reference-counting runtime: for the functions of the
stepping loop, which take arrays and never allocate. With the runtime, every call that passes
arrays increments and decrements their reference counts (atomic operations, and the tuple of
the packed model alone holds six arrays): that cost 2.8x the whole step (391 ns against
139 ns per step, ``bench/bench_step.py``). What allocates (the work arrays) stays in a thin
:func:`njit` wrapper that calls the kernel once.
"""

from __future__ import annotations

from collections.abc import Callable
import os
from typing import Any

NO_JIT = os.environ.get('GEAR_DYNAMICS_NO_JIT', '').strip().lower() not in ('', '0', 'false', 'no')

if NO_JIT:
    def njit(*args: Any, **kwargs: Any) -> Callable[..., Any]:
        """Return the function unchanged (the no-JIT switch is on)."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f
else:
    import numba

    def njit(*args: Any, **kwargs: Any) -> Callable[..., Any]:
        """numba.njit with on-disk caching and no fast-math (results must be reproducible)."""
        kwargs.setdefault('cache', True)
        kwargs.setdefault('nogil', True)
        kwargs.setdefault('error_model', 'numpy')
        if len(args) == 1 and callable(args[0]):
            return numba.njit(**kwargs)(args[0])
        return numba.njit(*args, **kwargs)


def kernel(*args: Any, **kwargs: Any) -> Callable[..., Any]:
    """:func:`njit` without the reference-counting runtime (the function must not allocate)."""
    if not NO_JIT:
        kwargs.setdefault('_nrt', False)
    return njit(*args, **kwargs)
