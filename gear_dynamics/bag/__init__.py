"""The recording format: the rosbag2 bag layout, CDR, the MCAP writer and the reader.

No rclpy. ``layout`` owns what a recording contains (topics with their types and QoS, sample
fields, the metadata schema), ``cdr`` the payload encoding, ``mcap_writer`` and ``writer`` write
bags, ``reader`` reads them back. What works on recordings is :mod:`gear_dynamics.offline`.
"""

from gear_dynamics.bag.reader import (
           bad_input_errors,
           bag_files,
           read,
           read_bag,
           Recording,
           RecordingError,
)

__all__ = ['bad_input_errors', 'bag_files', 'read', 'read_bag', 'Recording', 'RecordingError']
