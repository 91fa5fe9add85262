"""The simulator and the controller as separate processes, lockstep at 10 kHz, real DDS.

The topics must add nothing and lose nothing: the run over topics equals the core's offline
loop (the same plant, the same controller, the same disturbance) to rounding.
"""
from __future__ import annotations

import numpy as np

from conftest import installed_executable
from loop_support import SAMPLE_RATE_HZ, base_excitation, excitation_parameters, write_params
from loop_probe import LoopProbe

from iso_controller.core.excitation import AxisExcitation
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.simulate import simulate
from iso_controller import topics

SAMPLES = 3000          # 0.3 s at 10 kHz
DISTURBANCE = {
    'z': AxisExcitation('random', 0.05, start_hz=1.0, end_hz=300.0, seed=7),
    'rx': AxisExcitation('sine', 0.2, frequency_hz=37.0),
    'x': AxisExcitation('sweep', 0.03, start_hz=0.0, end_hz=400.0, duration_s=0.1),
}


def relative_error(measured, reference):
    return float(np.max(np.abs(measured - reference)) / np.max(np.abs(reference)))


def run_lockstep(ros_process, rclpy_context, tmp_path, controller_args=(), frame_subscribers=1):
    probe = LoopProbe(rclpy_context, SAMPLES)
    try:
        controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                                  '--ros-args', *controller_args])
        probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
        params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
            'duration_s': SAMPLES / SAMPLE_RATE_HZ, 'wait_for_subscribers': frame_subscribers,
            **excitation_parameters(DISTURBANCE)})
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                           '--ros-args', '--params-file', str(params)])
        probe.wait_for_sample(SAMPLES - 1, timeout=120.0)
        probe.spin_until(lambda: not np.isnan(probe.command[SAMPLES - 1, 0]), 20.0,
                         'the last command')
        assert sim.popen.wait(timeout=20.0) == 0, sim.output()
        assert controller.poll() is None, controller.output()
        return probe
    finally:
        probe.close()


def offline(controller):
    model = mechanism_model(default_rig())
    base = base_excitation(DISTURBANCE).samples(0, SAMPLES)
    law = None if controller is None else start_controller(model, controller)
    return simulate(DiscretePlant(model, SAMPLE_RATE_HZ), law, base, lifted=False)


def test_lockstep_over_topics_equals_offline_loop(ros_process, rclpy_context, tmp_path):
    probe = run_lockstep(ros_process, rclpy_context, tmp_path)
    reference = offline(ControllerSettings())
    # nothing lost: every sample and every command arrived
    # (a sample the controller was not yet there to answer is sent again: frames >= SAMPLES)
    assert not np.isnan(probe.payload_accel).any() and probe.frames >= SAMPLES
    assert not np.isnan(probe.command).any()
    assert np.array_equal(probe.frame_stamp_ns, np.arange(SAMPLES) * 100_000)
    # nothing added: the same numbers as the offline loop
    assert relative_error(probe.payload_accel, reference.payload_accel) < 1e-9
    assert relative_error(probe.leg_force, reference.sensor_force) < 1e-9
    assert relative_error(probe.command, reference.command) < 1e-9
    # and the loop isolates (not a trivially equal pair of zeros)
    assert np.max(np.abs(reference.command)) > 1.0


def test_mode_off_gives_the_open_loop(ros_process, rclpy_context, tmp_path):
    probe = run_lockstep(ros_process, rclpy_context, tmp_path, ['-p', 'mode:=off'])
    reference = offline(None)
    assert np.all(probe.command == 0.0)
    assert relative_error(probe.payload_accel, reference.payload_accel) < 1e-9
    closed = offline(ControllerSettings())
    assert relative_error(probe.payload_accel, closed.payload_accel) > 0.1


def test_recorded_lockstep_bag_reruns_to_the_recorded_commands(ros_process, rclpy_context,
                                                               tmp_path):
    """Record a closed-loop run with iso_record, then re-run the bag's sensor stream through
    the controller library with the same settings: the same commands, to rounding."""
    from iso_bags import open_bag, read_actuator_commands, read_sensor_frames
    from iso_bags.rerun import compare_commands, rerun_controller

    bag = tmp_path / 'session'
    recorder = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                            '--topics', topics.SENSOR_FRAME_TOPIC,
                            topics.ACTUATOR_COMMAND_TOPIC, '--progress-s', '0'])
    run_lockstep(ros_process, rclpy_context, tmp_path, ['-p', 'status_rate_hz:=1.0'],
                 frame_subscribers=2)      # the probe and the recorder
    assert recorder.stop(timeout=30.0) == 0, recorder.output()
    with open_bag(bag) as reader:
        frames = read_sensor_frames(reader)
        commands = read_actuator_commands(reader)
    assert np.unique(frames.sample_index).size == SAMPLES
    model = mechanism_model(default_rig())
    difference = compare_commands(rerun_controller(frames, model, ControllerSettings()),
                                  commands)
    assert difference.matched == SAMPLES
    assert difference.relative < 1e-9, difference
    assert difference.max_abs_n < 1e-6
