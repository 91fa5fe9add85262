"""Sessions as bags: an offline closed-loop run (core.simulate) written as the suite's
SensorFrame and ActuatorCommand messages, as the controller node would have produced them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iso_controller import topics as contract

from .arrays import (ACTUATOR_COMMAND_TYPE, SENSOR_FRAME_TYPE, encode_actuator_command,
                     encode_sensor_frame)
from .writer import BagWriter

__all__ = ['write_session']


def write_session(path, sample_rate_hz: float, leg_force, base_accel, payload_accel,
                  command=None, start_ns: int = 0, storage: str = 'mcap',
                  sensor_topic: str = '/' + contract.SENSOR_FRAME_TOPIC,
                  command_topic: str = '/' + contract.ACTUATOR_COMMAND_TOPIC,
                  **writer_options) -> Path:
    """Write one SensorFrame per sample (and one ActuatorCommand, if `command` is given).

    Sample n is stamped ``topics.sample_stamp_ns(n, sample_rate_hz, start_ns)`` in the header
    and as bag time; its command carries the same stamp and index.

    Args:
        leg_force, base_accel, payload_accel, command: (N, 6) arrays in the SensorFrame /
            ActuatorCommand units (N; m/s^2 and rad/s^2), e.g. a core SimulationResult's
            sensor_force, base_accel, payload_accel and command.
    """
    leg_force = np.asarray(leg_force, dtype=float)
    base_accel = np.asarray(base_accel, dtype=float)
    payload_accel = np.asarray(payload_accel, dtype=float)
    with BagWriter(path, storage=storage, **writer_options) as writer:
        writer.add_topic(sensor_topic, SENSOR_FRAME_TYPE)
        if command is not None:
            command = np.asarray(command, dtype=float)
            writer.add_topic(command_topic, ACTUATOR_COMMAND_TYPE)
        for n in range(leg_force.shape[0]):
            stamp = contract.sample_stamp_ns(n, sample_rate_hz, start_ns)
            # the force held over the interval ending at n: the previous command (lockstep)
            applied = command[n - 1] if (command is not None and n) else np.zeros(6)
            writer.write(sensor_topic, stamp, encode_sensor_frame(
                stamp, n, leg_force[n], base_accel[n], payload_accel[n], applied))
            if command is not None:
                writer.write(command_topic, stamp, encode_actuator_command(stamp, n, command[n]))
    return Path(path)
