"""What the fields of common ROS messages measure: their SI unit, and the stamp of a message.

One owner for what the offline tools read from any rig's bag: the unit a numeric field of a
standard message carries (REP 103; ``sensor_msgs/Imu.linear_acceleration`` is m/s^2, a
``JointState`` position rad), so that a signal of the wrong kind is refused by name rather than
taken silently, a message's ``header.stamp`` in integer nanoseconds, and a numeric field by its
dotted path (``linear_acceleration.x``, ``velocity[0]``).
"""

from __future__ import annotations

from typing import Any

#: Unit of a numeric field path, by message type and the path's leading part (longest first
#: wins). A type or path not listed (``std_msgs/Float64.data``) carries no unit of its own.
FIELD_UNITS: dict[str, tuple[tuple[str, str], ...]] = {
    'sensor_msgs/msg/Imu': (('linear_acceleration', 'm/s^2'), ('angular_velocity', 'rad/s'),
                            ('orientation', '1')),
    'geometry_msgs/msg/AccelStamped': (('accel.linear', 'm/s^2'), ('accel.angular', 'rad/s^2')),
    'geometry_msgs/msg/Accel': (('linear', 'm/s^2'), ('angular', 'rad/s^2')),
    'geometry_msgs/msg/AccelWithCovarianceStamped': (('accel.accel.linear', 'm/s^2'),
                                                      ('accel.accel.angular', 'rad/s^2')),
    'geometry_msgs/msg/TwistStamped': (('twist.linear', 'm/s'), ('twist.angular', 'rad/s')),
    'geometry_msgs/msg/Twist': (('linear', 'm/s'), ('angular', 'rad/s')),
    'geometry_msgs/msg/WrenchStamped': (('wrench.force', 'N'), ('wrench.torque', 'N*m')),
    'geometry_msgs/msg/Wrench': (('force', 'N'), ('torque', 'N*m')),
    'geometry_msgs/msg/Vector3Stamped': (),
    'geometry_msgs/msg/PointStamped': (('point', 'm'),),
    'geometry_msgs/msg/PoseStamped': (('pose.position', 'm'), ('pose.orientation', '1')),
    'sensor_msgs/msg/JointState': (('position', 'rad'), ('velocity', 'rad/s'),
                                   ('effort', 'N*m')),
    'sensor_msgs/msg/MagneticField': (('magnetic_field', 'T'),),
    'sensor_msgs/msg/Temperature': (('temperature', 'degC'), ('variance', 'degC^2')),
    'sensor_msgs/msg/FluidPressure': (('fluid_pressure', 'Pa'),),
    'sensor_msgs/msg/Range': (('range', 'm'), ('min_range', 'm'), ('max_range', 'm'),
                              ('field_of_view', 'rad')),
    'sensor_msgs/msg/BatteryState': (('voltage', 'V'), ('current', 'A')),
    'sensor_msgs/msg/TimeReference': (('time_ref', 's'),),
}

#: The unit every message's ``header`` fields carry (a stamp in s, and its sequence parts).
_HEADER = (('header.stamp', 's'),)


def field_unit(type_name: str, path: str) -> str | None:
    """The SI unit of a numeric field ``path`` of a ``type_name`` message, or None if unknown.

    ``type_name`` as a bag names it (``sensor_msgs/msg/Imu``); ``path`` dotted, with indices
    (``linear_acceleration.x``, ``velocity[0]``).
    """
    bare = '.'.join(part.partition('[')[0] for part in path.split('.'))
    for prefix, unit in _HEADER + FIELD_UNITS.get(type_name, ()):
        if bare == prefix or bare.startswith(prefix + '.'):
            return unit
    return None


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as integer ns."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def header_ns(msg: Any) -> int | None:
    """A message's ``header.stamp`` in integer ns, or None for a message without a header."""
    header = getattr(msg, 'header', None)
    return None if header is None else stamp_ns(header.stamp)


def field_value(msg: Any, path: str) -> float:
    """The numeric field ``path`` of a decoded message (dotted, with indices) as a float.

    Raises AttributeError, IndexError, TypeError or ValueError when the message has no such
    numeric field.
    """
    obj = msg
    for part in path.split('.'):
        name, _, index = part.partition('[')
        obj = getattr(obj, name)
        if index:
            obj = obj[int(index.rstrip(']'))]
    return float(obj)


def numeric_fields(msg: Any, prefix: str = '') -> list[str]:
    """The numeric field paths of a decoded message (what an error line offers instead)."""
    out = []
    for name in getattr(msg, '__slots__', ()):
        value = getattr(msg, name)
        key = prefix + name.lstrip('_')
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append(key)
        elif hasattr(value, '__slots__'):
            out += numeric_fields(value, key + '.')
    return out
