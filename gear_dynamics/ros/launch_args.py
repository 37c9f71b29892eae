"""What ``sim_node.launch.py``'s arguments pass to the node: only what was given.

A launch argument left at its empty default passes nothing, so the parameter file's
``record.enabled``, ``record.path`` and ``use_sim_time`` hold (a launch default written after the
file would silently win over it). Kept apart from the launch file so that it is tested where
``launch`` is not installed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: Launch argument -> (node parameter, type, description).
OVERRIDES: dict[str, tuple[str, type, str]] = {
    'use_sim_time': ('use_sim_time', bool, 'run on /clock (a replayed recording, a simulator); '
                     "true or false (default: the parameter file's, else false)"),
    'record': ('record.enabled', bool, 'record to MCAP from the start; true or false '
               "(default: the parameter file's record.enabled, else false)"),
    'record_path': ('record.path', str, "where the bag directories go (default: the parameter "
                    "file's record.path, else recordings)"),
}

_TRUE = ('true', 'yes', 'on', '1')
_FALSE = ('false', 'no', 'off', '0')


def node_overrides(given: Mapping[str, str]) -> dict[str, Any]:
    """The node parameters of the launch arguments that were given (non-empty).

    Parameters
    ----------
    given : mapping
        Launch argument name -> its value as launch substitutes it ('' when not given).

    Returns
    -------
    dict
        Node parameter name -> value, for the given arguments only.

    Raises
    ------
    ValueError
        A boolean argument that is not true or false, naming the argument and the value.
    """
    out: dict[str, Any] = {}
    for arg, (param, kind, _) in OVERRIDES.items():
        text = given.get(arg, '').strip()
        if not text:
            continue
        if kind is bool:
            if text.lower() not in _TRUE + _FALSE:
                raise ValueError(f'launch argument {arg}:={text!r}: expected true or false')
            out[param] = text.lower() in _TRUE
        else:
            out[param] = text
    return out
