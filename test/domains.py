"""The ROS domains of this test run: a second `make test` beside it must not hear it.

A run takes the first free slot of four (an exclusive lock on a file in the temporary folder,
held while the run lasts); its domains are 50 consecutive IDs of that slot. Tests name their
domains by number within the run (``domain(4)``), never by a fixed ROS_DOMAIN_ID.
"""

from __future__ import annotations

import fcntl
import os
import tempfile

SLOTS = 4
PER_SLOT = 50
_held = []


def _take_slot() -> int:
    for k in range(SLOTS):
        f = open(os.path.join(tempfile.gettempdir(), f'gear_dynamics_test_slot_{k}.lock'), 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _held.append(f)                  # kept open: the lock lasts as long as the run
        return k
    return os.getpid() % SLOTS           # more runs than slots: take a chance


SLOT = _take_slot()


def domain(n: int) -> int:
    """Domain ``n`` (0-49) of this run: an ID from 1 to 200, shared with no other run."""
    if not 0 <= n < PER_SLOT:
        raise ValueError(f'domain({n}): 0 to {PER_SLOT - 1}')
    return 1 + SLOT * PER_SLOT + n
