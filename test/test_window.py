"""The impact window's ring: compiled pushes and extremes against the plain numpy formulation.

The ring holds the newest ``size`` samples of the window's columns; the impact state and A come
from its extremes over the newest n. The compiled pass must give what numpy's take, copy and
min / max gave, float for float (NaN included: a sample that was not finite makes the extreme
NaN), however the pushes are cut and wherever they wrap.
"""

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.realtime.window import COLUMNS, ImpactWindow

#: The trace columns the twin pushes (realtime/outputs.py), the time's overwritten.
COLS = np.array([K.T_MIN, K.T_MAX, K.T_MIN, K.T_LAMBDA, K.T_LAMBDA_DOT, K.T_PHASE])
RATE = 20_000.0


def reference(pushes, size):
    """The newest ``size`` window rows after the pushes, oldest first (plain numpy)."""
    rows = []
    for trace, index in pushes:
        win = trace[:, COLS]
        win[:, 2] = index / RATE
        rows.extend(win)
    return np.array(rows[-size:]).reshape(-1, len(COLUMNS))


@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 40), cuts=st.lists(st.integers(0, 90), max_size=8),
       nan_at=st.one_of(st.none(), st.integers(0, 200)), n=st.integers(1, 60))
@example(size=5, cuts=[3, 4, 7], nan_at=None, n=5)             # wraps, then more than the ring
@example(size=4, cuts=[4], nan_at=1, n=4)                      # exactly the ring, a NaN
@example(size=1, cuts=[0, 1, 0, 2], nan_at=None, n=1)
def test_compiled_pushes_and_extremes_are_numpys(size, cuts, nan_at, n):
    rng = np.random.default_rng(size * 1000 + len(cuts))
    window = ImpactWindow(size)
    pushes = []
    start = 0
    for m in cuts:
        trace = rng.standard_normal((m, K.TRACE_COLS))
        if nan_at is not None and start <= nan_at < start + m:
            trace[nan_at - start, K.T_MIN] = np.nan
        index = np.arange(start, start + m, dtype=np.int64)
        window.push_trace(trace, COLS, index, RATE)
        pushes.append((trace, index))
        start += m
    want = reference(pushes, size)
    assert window.count == want.shape[0]
    got = window.last(size)
    np.testing.assert_array_equal(got, want)
    if window.count:
        part = want[-min(n, window.count):]
        lo, hi = window.extremes(n)
        np.testing.assert_array_equal([lo, hi], [part[:, 0].min(), part[:, 1].max()])
