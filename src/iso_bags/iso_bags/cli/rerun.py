"""iso_rerun: re-run a bag's sensor stream through the controller with given settings.

Reads the bag's sensor samples (leg_force; from the SensorFrameBatch topic if the bag has
one with messages, as an in-process loop records it, else from SensorFrame), feeds them
sample by sample through ``start_controller(model, settings)`` (as the node starts it),
writes the new ActuatorCommand messages to a new bag (--out, with the sensor messages
copied) or appends them to the input bag as a new storage file (--append, topic
--command-topic), and reports the difference to the commands recorded in the bag. Exit
status: 0; 1 if --check REL is given and the relative difference exceeds it; 2 on a user
error (bad bag, bad settings).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from iso_controller import topics as contract

from .. import (ACTUATOR_COMMAND_TYPE, BagError, BagWriter, append_file,
                encode_actuator_command, open_bag, read_actuator_commands, read_sensor_frames)
from ..errors import TopicNotFoundError
from ..rerun import compare_commands, rerun_controller
from .common import add_settings_options, model_from_args, run, settings_from_args

PROG = 'iso_rerun'


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('bag', help='input bag directory')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--out', help='new bag to write (sensor frames + new commands)')
    where.add_argument('--append', action='store_true',
                       help='add the new commands to the input bag as a new file')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help='storage of --out (default mcap)')
    parser.add_argument('--sensor-topic', default=None,
                        help='SensorFrame or SensorFrameBatch topic (default: '
                             f'{contract.SENSOR_FRAME_BATCH_TOPIC} if the bag has messages '
                             f'on it, else {contract.SENSOR_FRAME_TOPIC})')
    parser.add_argument('--recorded-topic', default=None,
                        help='recorded commands to compare with (default: '
                             f'{contract.ACTUATOR_COMMAND_BATCH_TOPIC} if the bag has '
                             f'messages on it, else {contract.ACTUATOR_COMMAND_TOPIC})')
    parser.add_argument('--command-topic', default=None,
                        help='topic of the new commands (default: /actuator_command with '
                             '--out, /rerun/actuator_command with --append)')
    parser.add_argument('--check', type=float, default=None, metavar='REL',
                        help='exit 1 if the relative difference to the recorded commands '
                             'exceeds REL (or if there are none)')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')
    add_settings_options(parser)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    with open_bag(args.bag) as bag:
        frames = read_sensor_frames(bag, args.sensor_topic)
        if len(frames) == 0:
            raise BagError(f'{args.bag}: topic {frames.topic} has no messages')
        try:
            recorded = read_actuator_commands(bag, args.recorded_topic)
        except TopicNotFoundError:
            recorded = None
        # --out copies the sensor messages as recorded (per sample or in batches)
        sensor_name = frames.topic
        sensor_type = bag.info.topics[sensor_name]
        sensor_raw = list(bag.raw_messages([sensor_name])) if args.out else []
    bag_rate = frames.sample_rate_hz()
    settings, explicit = settings_from_args(args, sample_rate_hz=round(bag_rate, 6))
    if 'sample_rate_hz' in explicit and math.isfinite(bag_rate) \
            and abs(settings.sample_rate_hz / bag_rate - 1) > 0.01:
        print(f'warning: sample_rate_hz = {settings.sample_rate_hz:g} Hz but the bag\'s stamps '
              f'say {bag_rate:g} Hz', file=sys.stderr)
    model = model_from_args(args)
    result = rerun_controller(frames, model, settings)

    def command_messages(topic):
        for k in range(len(result.force)):
            yield topic, int(result.bag_time_ns[k]), encode_actuator_command(
                int(result.stamps_ns[k]), int(result.sample_index[k]), result.force[k])

    written = None
    if args.out:
        topic = args.command_topic or '/' + contract.ACTUATOR_COMMAND_TOPIC
        with BagWriter(args.out, storage=args.storage) as writer:
            writer.add_topic(sensor_name, sensor_type)
            writer.add_topic(topic, ACTUATOR_COMMAND_TYPE)
            merged = sorted([(t, s, d) for t, _, s, d in sensor_raw]
                            + list(command_messages(topic)), key=lambda m: m[1])
            for t, s, d in merged:
                writer.write(t, s, d)
        written = {'bag': args.out, 'topic': topic}
    elif args.append:
        topic = args.command_topic or '/rerun/' + contract.ACTUATOR_COMMAND_TOPIC
        path = append_file(args.bag, {topic: ACTUATOR_COMMAND_TYPE}, command_messages(topic))
        written = {'bag': args.bag, 'topic': topic, 'file': path.name}

    report = {'bag': args.bag, 'samples': len(frames), 'bag_sample_rate_hz': bag_rate,
              'settings': settings.to_dict(), 'written': written,
              'difference': None if recorded is None else
              compare_commands(result, recorded).as_dict()}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f'{PROG}: {len(frames)} samples at {bag_rate:g} Hz re-run with mode '
              f'{settings.mode}, eta {settings.eta:g}, corner {settings.corner_frequency_hz:g} Hz, '
              f'zeta {settings.damping_ratio:g}, fs {settings.sample_rate_hz:g} Hz')
        if written:
            print(f'wrote {len(frames)} commands to {written["topic"]} in {written["bag"]}')
        diff = report['difference']
        if diff is None:
            print(f'no recorded commands on {args.recorded_topic or "the command topics"}: '
                  'nothing to compare')
        else:
            print(f'difference to recorded commands ({diff["matched"]} matched, '
                  f'{diff["only_recorded"]} only recorded, {diff["only_rerun"]} only re-run): '
                  f'max {diff["max_abs_n"]:.3e} N, relative {diff["relative"]:.3e}')
    if args.check is not None:
        diff = report['difference']
        if diff is None or not diff['matched'] or not diff['relative'] <= args.check:
            print(f'{PROG}: check failed: relative difference '
                  f'{None if diff is None else diff["relative"]} > {args.check}', file=sys.stderr)
            return 1
    return 0


def entry(argv=None) -> int:
    sys.exit(run(PROG, main, argv))
