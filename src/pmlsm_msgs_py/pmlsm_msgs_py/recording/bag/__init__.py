"""Write rosbag2-compatible MCAP bags without rosbag2 (pure Python, no rclpy).

PyPI has no rosbag2 wheels, so the bench writes what ``ros2 bag record -s mcap`` writes:

* a bag *directory* holding ``<dirname>_0.mcap`` and a ``metadata.yaml``
  (``rosbag2_bagfile_information``, version 9, storage identifier ``mcap``);
* in the MCAP file: profile ``ros2``; one schema per message type, named ``pkg/msg/Type``,
  encoding ``ros2msg``, whose data is the concatenated message definition built exactly as
  rosbag2_cpp's ``LocalMessageDefinitionSource`` builds it (see :func:`schema_text`); one
  channel per topic with message encoding ``cdr`` and the metadata ``offered_qos_profiles``
  (YAML text as rosbag2 dumps it) and ``topic_type_hash``; a ``rosbag2`` metadata record
  with the serialized bag information, as rosbag2's mcap plugin writes on close.

Crash safety: messages are grouped into chunks (each with a CRC of its uncompressed data)
of at most ``chunk_size`` bytes, and each finished chunk is handed to the operating system at
once (the file is written through, not buffered in the process). A chunk is also closed when
``flush_interval_s`` has passed since the last one, so a SIGKILL loses at most the chunk in
progress, i.e. at most ``chunk_size`` bytes or ``flush_interval_s`` seconds of messages. The
summary, indexes and metadata.yaml are written by :meth:`BagWriter.close`; a file cut short
by a crash still reads front to back with ``mcap.stream_reader.StreamReader`` up to its last
complete chunk, and :func:`recover` rewrites such a bag into a complete one.

Times are integer nanoseconds throughout (``log_time_ns``: when the recorder received the
message; ``publish_time_ns``: the publisher's source timestamp).
"""
from __future__ import annotations

from pmlsm_msgs_py.recording.bag.errors import BagError, DefinitionNotFoundError, TypeNameError
from pmlsm_msgs_py.recording.bag.qos import qos_profile_dict, qos_profiles_yaml
from pmlsm_msgs_py.recording.bag.recovery import MCAP_MAGIC, check_mcap, recover
from pmlsm_msgs_py.recording.bag.schema import (DELIMITER, MAX_RECURSION_DEPTH, METADATA_VERSION, default_share_dirs,
                                                schema_name, schema_text, split_type_name, type_description_hash)
from pmlsm_msgs_py.recording.bag.writer import BagWriter, TopicInfo

__all__ = [
    'BagError', 'DefinitionNotFoundError', 'TypeNameError', 'BagWriter', 'TopicInfo',
    'schema_text', 'schema_name', 'split_type_name', 'default_share_dirs', 'type_description_hash',
    'qos_profile_dict', 'qos_profiles_yaml', 'recover', 'check_mcap', 'MCAP_MAGIC', 'METADATA_VERSION', 'DELIMITER',
    'MAX_RECURSION_DEPTH',
]
