"""The controller on identified modes, over real services and parameters: the
identification_file parameter and ~/load_identification swap the law's Psi and frequencies
live and without a bump, say which source is active (status, diagnostics, the reply), and
refuse an unusable file keeping the old modes.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from conftest import installed_executable
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.identified_model import FORMAT, save_identification
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_interfaces.srv import LoadIdentification


def identification_file(path, model, scale=0.97):
    """A file as the identification writes it: modes 3 % below the rig file's (a heavier
    payload would do that), Psi scaled with them so it stays mass-normalised."""
    return save_identification(path, {
        'format': FORMAT, 'rig': model.rig.name,
        'natural_frequencies_hz': model.natural_frequencies_hz * scale,
        'psi': model.Psi * scale, 'damping_ratios': model.c_over_k * model.omega / 2})


def model_source(diagnostics):
    for status in reversed(diagnostics):
        values = {kv.key: kv.value for kv in status.values}
        if 'model_source' in values:
            return values['model_source']
    return None


def test_load_identification_swaps_the_modes_live_and_refuses_bad_files(
        ros_process, rclpy_context, tmp_path):
    model = mechanism_model(default_rig())
    good = identification_file(tmp_path / 'identification.json', model)
    probe = LoopProbe(rclpy_context, 200_000)
    diagnostics = []
    probe.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
                                   lambda m: diagnostics.extend(m.status), 50)
    ros_process([installed_executable('iso_controller', 'iso_controller_node'), '--ros-args',
                 '-p', 'status_rate_hz:=20.0'])
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                 '-p', 'wait_for_subscribers:=1', '-p', 'excitation.z.kind:=sine',
                 '-p', 'excitation.z.amplitude:=0.2', '-p', 'excitation.z.frequency_hz:=7.0'])
    probe.wait_for_sample(3000)
    probe.spin_until(lambda: model_source(diagnostics) is not None, 10.0, 'diagnostics')
    assert model_source(diagnostics).startswith('rig file')
    np.testing.assert_allclose(probe.status.natural_frequencies_hz,
                               model.natural_frequencies_hz, rtol=1e-9)

    client = probe.node.create_client(LoadIdentification,
                                      '/iso_controller/load_identification')
    swap_index = probe.last_index
    reply = probe.call(client, LoadIdentification.Request(path=str(good)))
    assert reply.success, reply.message
    assert str(good) in reply.model_source
    np.testing.assert_allclose(reply.natural_frequencies_hz,
                               0.97 * model.natural_frequencies_hz, rtol=1e-9)
    assert probe.get_parameters('iso_controller', 'identification_file') == [str(good)]
    diagnostics.clear()
    probe.spin_until(lambda: model_source(diagnostics) is not None, 10.0, 'diagnostics')
    assert str(good) in model_source(diagnostics)
    probe.spin_until(lambda: np.allclose(probe.status.natural_frequencies_hz,
                                         0.97 * model.natural_frequencies_hz), 5.0, 'status')
    # live and bumpless: the loop runs on and no command step around the swap is larger
    # than the steps of the steady loop before it
    probe.wait_for_sample(probe.last_index + 3000)
    commands = probe.command[:probe.last_index]
    steady = np.nanmax(np.abs(np.diff(commands[swap_index - 2000:swap_index], axis=0)))
    around = np.nanmax(np.abs(np.diff(commands[swap_index:swap_index + 2500], axis=0)))
    assert not np.isnan(commands[swap_index - 2000:]).any(), 'commands lost'
    assert around < 1.5 * steady, (around, steady)

    # refused, the old modes kept: a broken file, a file of another rig, a missing one
    broken = tmp_path / 'broken.json'
    broken.write_text('{"format": "iso_identification/1", "psi": [[1.0]], '
                      '"natural_frequencies_hz": [1, 2, 3, 4, 5, 6]}')
    other = identification_file(tmp_path / 'other.json', model, scale=1.0)
    text = other.read_text().replace('"psi": [', '"psi_was": [', 1)
    other.write_text(text)
    for path, words in ((broken, "'psi'"), (other, "'psi' is missing"),
                        (tmp_path / 'missing.json', 'cannot read')):
        reply = probe.call(client, LoadIdentification.Request(path=str(path)))
        assert not reply.success and 'kept' in reply.message, reply.message
        assert words in reply.message, reply.message
        assert str(good) in reply.model_source
        np.testing.assert_allclose(reply.natural_frequencies_hz,
                                   0.97 * model.natural_frequencies_hz, rtol=1e-9)
    (result,) = probe.set_parameters('iso_controller',
                                     identification_file=str(tmp_path / 'missing.json'))
    assert not result.successful and 'cannot read' in result.reason
    assert probe.get_parameters('iso_controller', 'identification_file') == [str(good)]

    # an empty path: the rig file's modes again
    reply = probe.call(client, LoadIdentification.Request(path=''))
    assert reply.success and reply.model_source.startswith('rig file'), reply.message
    np.testing.assert_allclose(reply.natural_frequencies_hz, model.natural_frequencies_hz,
                               rtol=1e-9)
    probe.close()


def test_controller_starts_on_an_identification_file_and_refuses_a_bad_one(
        ros_process, rclpy_context, tmp_path):
    model = mechanism_model(default_rig())
    good = identification_file(tmp_path / 'identification.json', model)
    probe = LoopProbe(rclpy_context, 1000)
    exe = installed_executable('iso_controller', 'iso_controller_node')
    bad = ros_process([exe, '--ros-args', '-p',
                       f'identification_file:={tmp_path / "missing.json"}'])
    bad.popen.wait(timeout=30)
    assert bad.poll() != 0
    assert 'cannot read identification file' in bad.output(), bad.tail()
    ros_process([exe, '--ros-args', '-p', f'identification_file:={good}'])
    probe.spin_until(lambda: probe.status is not None, 20.0, 'status')
    np.testing.assert_allclose(probe.status.natural_frequencies_hz,
                               0.97 * model.natural_frequencies_hz, rtol=1e-9)
    probe.close()
