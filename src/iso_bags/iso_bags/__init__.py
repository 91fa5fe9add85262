"""The suite's bag tools. This package is the bag library (typestore, writer, reader and
array helpers; no rclpy); ``iso_bags.analysis`` is the transmissibility analysis (numpy,
scipy) and ``iso_bags.cli`` the command-line tools (iso_record, iso_replay, iso_rerun,
iso_analyze).

    from iso_bags import open_bag, read_sensor_frames, BagWriter
"""

from .arrays import (ACTUATOR_COMMAND_BATCH_TYPE, ACTUATOR_COMMAND_TYPE,
                     SENSOR_FRAME_BATCH_TYPE, SENSOR_FRAME_TYPE, ActuatorCommands, SensorFrames,
                     encode_actuator_command, encode_actuator_command_batch,
                     encode_sensor_frame, encode_sensor_frame_batch, read_actuator_commands,
                     read_sensor_frames)
from .errors import (BagCorruptError, BagError, BagNotFoundError, BagWriteError,
                     SuiteTypesError, TopicNotFoundError)
from .reader import Bag, BagInfo, open_bag, resolve_topic
from .typestore import suite_type_names, suite_typestore
from .sessions import write_session
from .writer import STORAGES, BagWriter, append_file, write_messages

__all__ = [
    'ACTUATOR_COMMAND_TYPE', 'SENSOR_FRAME_TYPE', 'ACTUATOR_COMMAND_BATCH_TYPE',
    'SENSOR_FRAME_BATCH_TYPE', 'ActuatorCommands', 'SensorFrames', 'encode_actuator_command',
    'encode_sensor_frame', 'encode_actuator_command_batch', 'encode_sensor_frame_batch',
    'read_actuator_commands', 'read_sensor_frames', 'BagCorruptError', 'BagError',
    'BagNotFoundError', 'BagWriteError',
    'SuiteTypesError', 'TopicNotFoundError', 'Bag', 'BagInfo', 'open_bag', 'resolve_topic',
    'suite_type_names', 'suite_typestore', 'STORAGES', 'BagWriter', 'append_file', 'write_messages',
    'write_session',
]
