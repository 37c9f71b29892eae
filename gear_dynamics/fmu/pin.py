"""One instance of the FMU's own library kept for the life of the process (a packager fix).

pythonfmu3 0.3.4 keeps the guard of the Python interpreter (``PyState``) in a global
``std::shared_ptr`` of its export library, and releases it twice when the library is unloaded
(at ``dlclose`` or at the end of the process): the library's static destructors destroy the
global, then its ``__attribute__((destructor))`` function
(``finalizePythonInterpreter``) assigns ``nullptr`` to the destroyed object, whose control
block it still points to. When the global was the last owner (every instance freed, as a tool
does before it exits), that second release decrements a count inside freed heap: glibc aborts
later with "corrupted double-linked list" (found with a hardware watchpoint on the chunk: the
write comes from ``finalizePythonInterpreter`` in ``_dl_fini``). Windows runs ``DllMain``
before the static destructors, which is the order the code assumed: nothing to do there.

:func:`pin` makes one more instance through the library's own FMI entry point and never frees
it: its owner of the guard outlives both releases, so the first frees nothing and the second
frees the guard once. The library is opened once more too (``RTLD_NOLOAD``: the copy the tool
loaded), so that an importer's ``dlclose`` does not unload code that still runs at exit. The
pinned instance is an empty slave (:data:`PIN_NAME`): no twin, no buffers.

FMI 2.0 (pythonfmu 0.7.0, whose wheel has no source) aborts at exit the same way, but there
the guard is gone before the end however many instances hold it (a hardware watchpoint found
its control block freed long before ``finalizePythonInterpreter`` writes into it; a pinned
instance did not change a minimal pythonfmu 0.7 FMU's 10 aborts in 12 processes): no pin
there (README: The twin as an FMU).
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys
from typing import Any

#: The instance name of the pinned instance; the slave skips its set-up for it.
PIN_NAME = 'gear_dynamics: the packager guard pin'
# Library path -> what must stay alive with the instance (handle, instance, log callback).
_PINS: dict[str, tuple[Any, ...]] = {}


def needed() -> bool:
    """True where pythonfmu3's library releases its guard twice (not on Windows)."""
    return not sys.platform.startswith('win')


def _library(resources: str, model_identifier: str) -> str | None:
    """The FMU's binary that this process has loaded: the copy beside ``resources``."""
    root = os.path.dirname(os.path.normpath(resources))
    for path in sorted(glob.glob(os.path.join(root, 'binaries', '*', model_identifier + '.*'))):
        try:
            ctypes.CDLL(path, mode=os.RTLD_NOLOAD)
        except OSError:
            continue
        return os.path.realpath(path)
    return None


def pin(resources: str | None, model_identifier: str) -> bool:
    """Pin the FMI 3.0 library beside ``resources`` once per process.

    Parameters
    ----------
    resources : str or None
        The FMU's resources folder, as the packager gave it to the slave.
    model_identifier : str
        The binary's name without its suffix.

    Returns
    -------
    bool
        True if the library is pinned (now or before), False where nothing was done (Windows,
        no resources, a binary this process did not load).
    """
    if not (needed() and resources):
        return False
    path = _library(resources, model_identifier)
    if path is None:
        return False
    if path not in _PINS:
        lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD)
        instance, log = _instantiate(lib, resources)
        if not instance:
            return False
        _PINS[path] = (lib, instance, log)
    return True


def pinned() -> list[str]:
    """The libraries pinned in this process (paths)."""
    return list(_PINS)


def _ignore_fmi3_log(env: Any, status: int, category: bytes, message: bytes) -> None:
    pass


_FMI3_LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                             ctypes.c_char_p)


def _instantiate(lib: ctypes.CDLL, resources: str) -> tuple[Any, Any]:
    """The pinned instance (``fmi3InstantiateCoSimulation``) and its log callback."""
    f = lib.fmi3InstantiateCoSimulation
    f.restype = ctypes.c_void_p
    f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool,
                  ctypes.c_bool, ctypes.c_bool, ctypes.c_bool, ctypes.c_void_p, ctypes.c_size_t,
                  ctypes.c_void_p, _FMI3_LOG, ctypes.c_void_p]
    log = _FMI3_LOG(_ignore_fmi3_log)
    instance = f(PIN_NAME.encode(), b'', os.fsencode(resources), False, False, False, False,
                 None, 0, None, log, None)
    return instance, log
