"""Sessions as bags: an offline closed-loop run (core.simulate) written as the suite's
SensorFrame and ActuatorCommand messages, as the controller node would have produced them,
or, with ``batch``, as an in-process loop publishes them (batches, thinned per-sample
topics)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iso_controller import topics as contract

from .arrays import (ACTUATOR_COMMAND_BATCH_TYPE, ACTUATOR_COMMAND_TYPE,
                     SENSOR_FRAME_BATCH_TYPE, SENSOR_FRAME_TYPE, encode_actuator_command,
                     encode_actuator_command_batch, encode_sensor_frame,
                     encode_sensor_frame_batch)
from .writer import BagWriter

__all__ = ['write_session']


def write_session(path, sample_rate_hz: float, leg_force, base_accel, payload_accel,
                  command=None, start_ns: int = 0, storage: str = 'mcap',
                  sensor_topic: str = '/' + contract.SENSOR_FRAME_TOPIC,
                  command_topic: str = '/' + contract.ACTUATOR_COMMAND_TOPIC,
                  batch: int | None = None, **writer_options) -> Path:
    """Write one SensorFrame per sample (and one ActuatorCommand, if `command` is given).

    Sample n is stamped ``topics.sample_stamp_ns(n, sample_rate_hz, start_ns)`` in the header
    and as bag time; its command carries the same stamp and index.

    Args:
        leg_force, base_accel, payload_accel, command: (N, 6) arrays in the SensorFrame /
            ActuatorCommand units (N; m/s^2 and rad/s^2), e.g. a core SimulationResult's
            sensor_force, base_accel, payload_accel and command.
        batch: write as an in-process loop publishes: every sample in SensorFrameBatch /
            ActuatorCommandBatch messages of `batch` samples (topics ``<sensor_topic>_batch``,
            ``<command_topic>_batch``, bag time that of the batch's last sample), and only
            every `batch`-th sample on the per-sample topics.
    """
    leg_force = np.asarray(leg_force, dtype=float)
    base_accel = np.asarray(base_accel, dtype=float)
    payload_accel = np.asarray(payload_accel, dtype=float)
    count = leg_force.shape[0]
    stamps = np.array([contract.sample_stamp_ns(n, sample_rate_hz, start_ns)
                       for n in range(count)], dtype=np.int64)
    if command is not None:
        command = np.asarray(command, dtype=float)
        # the force held over the interval ending at n: the previous command (lockstep)
        applied = np.vstack([np.zeros((1, 6)), command[:-1]])
    else:
        applied = np.zeros((count, 6))
    every = 1 if batch is None else int(batch)
    sensor_batch_topic, command_batch_topic = sensor_topic + '_batch', command_topic + '_batch'
    with BagWriter(path, storage=storage, **writer_options) as writer:
        writer.add_topic(sensor_topic, SENSOR_FRAME_TYPE)
        if command is not None:
            writer.add_topic(command_topic, ACTUATOR_COMMAND_TYPE)
        if batch is not None:
            writer.add_topic(sensor_batch_topic, SENSOR_FRAME_BATCH_TYPE)
            if command is not None:
                writer.add_topic(command_batch_topic, ACTUATOR_COMMAND_BATCH_TYPE)
        for n in range(count):
            stamp = int(stamps[n])
            if n % every == 0:
                writer.write(sensor_topic, stamp, encode_sensor_frame(
                    stamp, n, leg_force[n], base_accel[n], payload_accel[n], applied[n]))
                if command is not None:
                    writer.write(command_topic, stamp,
                                 encode_actuator_command(stamp, n, command[n]))
            if batch is not None and (n % every == every - 1 or n == count - 1):
                rows = slice(n - n % every, n + 1)
                first = rows.start
                writer.write(sensor_batch_topic, stamp, encode_sensor_frame_batch(
                    first, stamps[rows], leg_force[rows], base_accel[rows],
                    payload_accel[rows], applied[rows]))
                if command is not None:
                    writer.write(command_batch_topic, stamp, encode_actuator_command_batch(
                        first, stamps[rows], command[rows]))
    return Path(path)
