"""What one sample costs on the in-process loop's path (iso_rig), piece by piece, no ROS.

    python bench/bench_loop_costs.py [--repeats 7] [--samples 20000]

At 10 kHz a sample has 100 us. The loop's path per sample: the sensor frame decoded
(protocol.decode_sensor), run through the bridge's engine (stream checks, calibration,
watchdog: BridgeEngine.on_sensor), the law stepped (DiscreteController.step), the answer
checked and limited (BridgeEngine.answer) and encoded (protocol.encode_command), and the
sample recorded (SampleRecords.add). A sample the loop skips (a newer one was waiting) still
costs the decode, the engine and the record. Prints the median over repeats of each piece,
us per sample, and their sum: what the loop's thread needs per sample before any waiting,
the answer's checks (BridgeEngine.answer, not timed here), the socket calls or the ROS
thread; compare it with the period. Then the whole answered sample as the loop runs it
(no socket), and what one frame of a 1000-frame backlog costs (a loop back from a stall
catches up when that is well under the period). A second table: the law's work for a
wake-up that finds N missed samples, stepped one by one against DiscreteController.catch_up.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from iso_controller.core.loop import LoopSample, SampleRecords
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_daq_bridge import protocol
from iso_daq_bridge.bridge_core import BridgeConfig, BridgeEngine
from iso_daq_bridge.bridge_node import default_calibration_path
from iso_daq_bridge.calibration import load_calibration


def per_sample_us(work, samples: int, repeats: int) -> float:
    """Median over repeats of the time per call of work(n), n = 0 .. samples - 1, us."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for n in range(samples):
            work(n)
        times.append((time.perf_counter() - start) / samples)
    return 1e6 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--samples', type=int, default=20000)
    args = parser.parse_args()
    rate = 10000.0
    calibration = load_calibration(default_calibration_path())
    channels = calibration.channel_count
    data = [protocol.encode_sensor(n, round(n * 1e9 / rate), np.zeros(channels), 1)
            for n in range(args.samples)]
    # The engine sees one continuous stream over every repeat (fresh sequences, no gaps);
    # its watchdog never trips, its first calibration-bias window of frames is included.
    template = protocol.decode_sensor(data[0], channels)
    stream = iter([protocol.SensorFrame(n, round(n * 1e9 / rate), template.values, 1)
                   for n in range(args.samples * args.repeats)])
    engine = BridgeEngine(calibration, BridgeConfig(sample_rate_hz=rate,
                                                    watchdog_samples=1 << 30))

    def on_sensor(_n):
        engine.on_sensor(next(stream), time.time_ns(), time.monotonic())

    controller = start_controller(mechanism_model(default_rig()),
                                  ControllerSettings(sample_rate_hz=rate, loop_delay_samples=1))
    force = np.zeros(6)
    records = SampleRecords()
    sample = LoopSample(0, 0, force, force, force, force, 0)
    volts = np.zeros(calibration.output_count)
    rows = [
        ('decode_sensor', lambda n: protocol.decode_sensor(data[n], channels)),
        ('engine.on_sensor', on_sensor),
        ('controller.step (continuous, 10 kHz)', lambda n: controller.step(force)),
        ('encode_command', lambda n: protocol.encode_command(n, volts, 1)),
        ('records.add', lambda n: records.add(sample, force, False, 0, True, 0)),
    ]
    print(f'us per sample, median of {args.repeats} runs of {args.samples} samples')
    figures = {}
    for label, work in rows:
        figures[label] = per_sample_us(work, args.samples, args.repeats)
        print(f'  {label:<40} {figures[label]:8.2f}')
    answered = sum(figures.values())
    skipped = figures['decode_sensor'] + figures['engine.on_sensor'] + figures['records.add']
    print(f"  {'sum, an answered sample':<40} {answered:8.2f}")
    print(f"  {'sum, a skipped sample':<40} {skipped:8.2f}")
    print(f'  period at {rate:g} Hz: {1e6 / rate:.0f} us')
    whole_path(calibration, data, rate, args.samples, args.repeats)
    catch_up_table(controller, args.repeats)


class _Backend:
    """A backend with no socket: poll hands out the frames put in `waiting`, write encodes."""

    def __init__(self):
        self.waiting = []

    def poll(self, _timeout_s):
        items, self.waiting = self.waiting, []
        return items

    def write(self, output, counter):
        protocol.encode_command(output.answered_sequence, output.volts, output.session,
                                output.flags, counter, output.version)
        return True


#: Frames waiting at one wake-up in the backlog row (a 100 ms stall at 10 kHz).
BACKLOG = 1000
#: Samples of the rows timed one by one (with and without a sleep before each).
AFTER_SLEEP = 4000


def whole_path(calibration, data, rate: float, samples: int, repeats: int) -> None:
    """One answered sample as iso_rig's loop runs it, without the socket calls: the frame
    decoded, BridgeLoopIO.wait (the engine), then the loop's handling (supervisor, law,
    BridgeLoopIO.write: the engine's answer checks and limits, encoding; the record).
    The pieces above leave out the answer's checks and the loop's own bookkeeping. Then a
    frame of a backlog: what a loop back from a stall pays per frame to catch up; then
    single answered samples timed one by one, back to back and each after a 300 us sleep
    (median): what a loop that sleeps between frames pays (busy_poll_s)."""
    from iso_controller.core.loop import LoopRuntime
    from iso_controller.core.supervisor import Supervisor
    from iso_daq_bridge.loop_io import BridgeLoopIO

    channels = calibration.channel_count
    wakeups = max(1, samples // BACKLOG)
    # one continuous stream over every row below
    total = samples * repeats + BACKLOG * wakeups * repeats + AFTER_SLEEP
    frames = iter([protocol.encode_sensor(n, round(n * 1e9 / rate), np.zeros(channels), 1)
                   for n in range(total)])
    backend = _Backend()
    engine = BridgeEngine(calibration, BridgeConfig(sample_rate_hz=rate, bias_window=0),
                          by_stamp=False)
    io = BridgeLoopIO(engine, backend)
    runtime = LoopRuntime(io, start_controller(
        mechanism_model(default_rig()),
        ControllerSettings(sample_rate_hz=rate, loop_delay_samples=1)), Supervisor())

    def answered(_n):
        backend.waiting = [(protocol.decode_sensor(next(frames), channels), time.time_ns())]
        runtime.handle(io.wait(0.0))

    figure = per_sample_us(answered, samples, repeats)
    print(f"  {'the whole answered sample (no socket)':<40} {figure:8.2f}")

    # A loop back from a stall: BACKLOG frames waiting at one wake-up, the newest answered,
    # the others missed (they cross as one SampleBlock: BridgeEngine.on_backlog).
    def behind(_n):
        backend.waiting = [(protocol.decode_sensor(next(frames), channels), time.time_ns())
                           for _ in range(BACKLOG)]
        runtime.handle(io.wait(0.0))

    figure = per_sample_us(behind, wakeups, repeats) / BACKLOG
    print(f"  {f'a frame of a {BACKLOG}-frame backlog':<40} {figure:8.2f}")

    # The same answered sample after the loop slept (as it does between frames when it
    # does not spin): caches and the CPU gone cold cost more than the work itself.
    for gap_us in (0, 300):
        times = []
        for _ in range(AFTER_SLEEP // 2):
            if gap_us:
                time.sleep(gap_us * 1e-6)
            start = time.perf_counter()
            answered(0)
            times.append(time.perf_counter() - start)
        label = f'one answered sample, {gap_us} us asleep before'
        print(f'  {label:<40} {1e6 * statistics.median(times):8.2f}')


def catch_up_table(controller, repeats: int) -> None:
    """The law's work for a wake-up that finds N missed samples: N steps (the old policy,
    which stopped at 10) against one DiscreteController.catch_up, inputs stacked from the
    LoopSamples as LoopRuntime does, us per wake-up."""
    rng = np.random.default_rng(0)
    print('law over N missed samples, us per wake-up (median of '
          f'{repeats} runs of 200 wake-ups)')
    print(f"  {'N':>5} {'N steps':>10} {'catch_up':>10}")
    for count in (1, 10, 64, 1000):
        missed = [LoopSample(k, 0, rng.normal(size=6), rng.normal(size=6), np.zeros(6),
                             np.zeros(6), 0) for k in range(count)]

        def steps(_n, missed=missed):
            for m in missed:
                controller.step(m.leg_force, m.applied_force, m.base_accel)

        def caught(_n, missed=missed):
            controller.catch_up(np.array([m.leg_force for m in missed]),
                                np.array([m.applied_force for m in missed]),
                                np.array([m.base_accel for m in missed]))
        wakeups = 200 if count < 1000 else 20
        print(f'  {count:5d} {per_sample_us(steps, wakeups, repeats):10.1f} '
              f'{per_sample_us(caught, wakeups, repeats):10.1f}')


if __name__ == '__main__':
    main()
