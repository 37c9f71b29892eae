"""The node's parameter file read without rclpy, for the command line (``--params-file``).

The same file ``sim_node --ros-args --params-file`` takes: YAML with a ``ros__parameters``
mapping under ``/**`` (every node) and/or the node's name, nested keys joined with dots as ROS
does. Only plain YAML is read here; the node itself checks every type and range.
"""

from __future__ import annotations

from typing import Any

from gear_dynamics.model.params import DEFAULT_TORQUE, PhysicalParams
from gear_dynamics.model.validation import ParameterError

GEAR_PREFIX = 'gear.'


def _flatten(d: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def load(path: str, node_name: str = 'sim_node') -> dict[str, Any]:
    """The flat parameters a parameter file gives ``node_name`` (its own section over ``/**``).

    Raises OSError for an unreadable file and ValueError for one that is not a parameter file.
    """
    import yaml
    with open(path) as f:
        try:
            doc = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ValueError(f'{path}: not YAML ({e.__class__.__name__})') from None
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: not a ROS 2 parameter file (no node sections)')
    values: dict[str, Any] = {}
    found = False
    for key in ('/**', node_name, '/' + node_name):
        section = doc.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            values.update(_flatten(section['ros__parameters']))
            found = True
    if not found:
        raise ValueError(f'{path}: no ros__parameters for /** or {node_name}')
    return values


def gear_set(values: dict[str, Any]) -> PhysicalParams:
    """The SI gear set of a parameter file: MODEL.md's defaults with its ``gear.*`` values.

    Raises ParameterError naming a ``gear.*`` key that is unknown or out of range.
    """
    base = PhysicalParams().as_dict()
    for key, value in values.items():
        if key.startswith(GEAR_PREFIX):
            name = key[len(GEAR_PREFIX):]
            if name not in base:
                raise ParameterError(key, value, 'a gear.* parameter of sim_node')
            base[name] = value
    return PhysicalParams.from_dict(base)


def operating_torque(values: dict[str, Any]) -> float:
    """``operating_point.torque`` of a parameter file, N*m (default 96.25)."""
    return float(values.get('operating_point.torque', DEFAULT_TORQUE))


def dump(phys: PhysicalParams, path: str, comments: list[str] = ()) -> None:
    """Write a gear set as a parameter file ``sim_node --ros-args --params-file`` runs as it is.

    Every ``gear.*`` parameter of the node under ``/**``, in SI; ``comments`` go on top, one
    ``#`` line each. :func:`gear_set` reads it back (an empty series as ``[0.0]``, the same
    gear set).
    """
    import yaml
    gear: dict[str, Any] = {}
    for key, value in phys.as_dict().items():
        if value is None:                    # khm_ref: derived, not a node parameter
            continue
        if isinstance(value, (list, tuple)):
            # An empty list carries no type in ROS parameters: 'no harmonics' is [0.0].
            value = [float(v) for v in value] or [0.0]
        gear[key] = value
    text = yaml.safe_dump({'/**': {'ros__parameters': {'gear': gear}}}, sort_keys=False)
    with open(path, 'w') as f:
        f.writelines(f'# {line}\n' for line in comments)
        f.write(text)
