"""The controller on identified modes, over real services and parameters: the
identification_file parameter and ~/load_identification swap the law's Psi and frequencies
live and without a bump, say which source is active (status, diagnostics, the reply), and
refuse an unusable file keeping the old modes.
"""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point

from conftest import installed_executable
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.identified_model import (FORMAT, load_identification,
                                                  save_identification)
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_interfaces.srv import LoadIdentification, SetPayload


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

    # set_payload builds on the rig file: the parameter says the file is no longer in use,
    # and naming the file again loads it again
    rig = model.rig
    payload = probe.node.create_client(SetPayload, '/iso_controller/set_payload')
    reply = probe.call(payload, SetPayload.Request(
        mass=float(rig.mass), inertia=[float(v) for v in np.ravel(rig.inertia)],
        center_of_mass=Point(x=float(rig.center_of_mass[0]), y=float(rig.center_of_mass[1]),
                             z=float(rig.center_of_mass[2]))))
    assert reply.success, reply.message
    np.testing.assert_allclose(reply.natural_frequencies_hz, model.natural_frequencies_hz,
                               rtol=1e-9)
    assert probe.get_parameters('iso_controller', 'identification_file') == ['']
    diagnostics.clear()
    probe.spin_until(lambda: model_source(diagnostics) is not None, 10.0, 'diagnostics')
    assert model_source(diagnostics) == 'set_payload on the rig file'
    reply = probe.call(client, LoadIdentification.Request(path=str(good)))
    assert reply.success and str(good) in reply.model_source, reply.message
    np.testing.assert_allclose(reply.natural_frequencies_hz,
                               0.97 * model.natural_frequencies_hz, rtol=1e-9)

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


def test_identify_payload_closes_the_payload_case_by_data(ros_process, rclpy_context,
                                                          tmp_path):
    """test_nodes_closed_loop's payload case (+50 % mass, centre of mass 10 mm off in x and
    z, the controller not told), closed by ~/identify_payload instead of set_payload; a run
    that cannot see every mode is refused and keeps the old payload."""
    from loop_support import (SWEEP_PERIOD_S, excitation_parameters, identify_window,
                              write_params)

    from iso_controller.core.identify import isotropy_spread, modal_sweep
    from iso_controller.core.settings import ControllerSettings
    from iso_interfaces.srv import IdentifyPayload

    rig = default_rig()
    model = mechanism_model(rig)
    probe = LoopProbe(rclpy_context, 300_000)
    ros_process([installed_executable('iso_controller', 'iso_controller_node'), '--ros-args',
                 '-p', 'input:=frame', '-p', 'status_rate_hz:=20.0'])
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
        'wait_for_subscribers': 2, 'publish_legs': False, 'publish_imu': False,
        'clock_every': 0})
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                       '--ros-args', '--params-file', str(params)])
    heavier = rig.with_payload(rig.mass * 1.5, rig.center_of_mass + np.array([0.01, 0.0, 0.01]),
                               np.asarray(rig.inertia) * 1.5)
    true_model = mechanism_model(heavier)
    request = SetPayload.Request(mass=float(heavier.mass), inertia=[
        float(v) for v in heavier.inertia.ravel()], center_of_mass=Point(
            x=float(heavier.center_of_mass[0]), y=float(heavier.center_of_mass[1]),
            z=float(heavier.center_of_mass[2])))
    sim_payload = probe.node.create_client(SetPayload, '/iso_plant_sim/set_true_payload')
    assert probe.call(sim_payload, request).success
    probe.wait_for_sample(2000)
    client = probe.node.create_client(IdentifyPayload, '/iso_controller/identify_payload')

    def finished(timeout=400.0):
        outcome = {}

        def done():
            reply = probe.call(client, IdentifyPayload.Request(result_only=True))
            outcome['reply'] = reply
            return reply.state in ('applied', 'estimated', 'refused')
        probe.spin_until(done, timeout, 'identify_payload to finish')
        return outcome['reply']

    # refused before it starts: too short for this rig
    reply = probe.call(client, IdentifyPayload.Request(duration_s=1.0))
    assert not reply.success and 'too short' in reply.message, reply.message
    # refused after the run: a band that misses the 95 Hz modes of the heavier payload
    reply = probe.call(client, IdentifyPayload.Request(duration_s=5.0, band_low_hz=20.0,
                                                       band_high_hz=60.0))
    assert reply.success and reply.state == 'injecting', reply.message
    reply = finished()
    assert reply.state == 'refused' and 'a mode missing' in reply.message, reply.message
    assert 'old payload kept' in reply.message
    probe.spin_for(0.3)
    np.testing.assert_allclose(probe.status.natural_frequencies_hz,
                               model.natural_frequencies_hz, rtol=1e-9)

    # the real run: applied
    output = tmp_path / 'identified.json'
    reply = probe.call(client, IdentifyPayload.Request(duration_s=8.0, band_low_hz=20.0,
                                                       output_file=str(output)))
    assert reply.success, reply.message
    reply = finished()
    assert reply.success and reply.state == 'applied', reply.message
    assert reply.mass == pytest.approx(heavier.mass, rel=0.01)
    com = np.array([reply.center_of_mass.x, reply.center_of_mass.y, reply.center_of_mass.z])
    assert np.linalg.norm(com - heavier.center_of_mass) < 1e-3
    assert 0 < reply.mass_std < 0.01 * heavier.mass
    inertia = np.asarray(reply.inertia).reshape(3, 3)
    np.testing.assert_allclose(inertia, heavier.inertia, atol=0.01 * heavier.inertia.max(),
                               err_msg=output.read_text())
    np.testing.assert_allclose(reply.natural_frequencies_hz, true_model.natural_frequencies_hz,
                               rtol=0.005)
    assert load_identification(output, model)['mass'] == pytest.approx(reply.mass)

    # isotropy back, measured like test_nodes_closed_loop
    results = probe.set_parameters('iso_plant_sim', **excitation_parameters(
        modal_sweep(model, SWEEP_PERIOD_S)))
    assert all(r.successful for r in results), [r.reason for r in results]
    # 5 s: the law restarted from rest on a plant still ringing from the injection; its
    # 1 Hz high-pass and integrators settle before the 1-20 Hz band is measured
    start = probe.last_index + 50_000
    probe.wait_for_sample(start + 5_000, timeout=180.0)
    sl = slice(start, start + 5_000)
    assert not np.isnan(probe.payload_accel[sl]).any(), 'samples lost in the window'
    corner, damping, eta = identify_window(true_model, ControllerSettings(),
                                           probe.base_accel[sl], probe.payload_accel[sl])
    for name, values, design in (('corner', corner, 5.0), ('damping', damping, 1.0),
                                 ('eta', eta, 0.5)):
        assert np.all(np.abs(values / design - 1.0) <= 0.02), (name, values)
        assert isotropy_spread(values) <= 0.02, (name, values)
    print(f'\n  identify_payload: mass error {reply.mass / heavier.mass - 1:.2e}, centre of mass '
          f'error {np.linalg.norm(com - heavier.center_of_mass) * 1e3:.3f} mm, inertia error '
          f'{np.abs(inertia - heavier.inertia).max():.2e} kg m^2')
    print(f'  closed by data: corner {np.round(corner, 3)}, damping {np.round(damping, 3)},'
          f' eta {np.round(eta, 3)}')
    assert sim.poll() is None
    probe.close()


def test_identify_payload_on_the_in_process_loop(ros_process, rclpy_context, tmp_path):
    """iso_sim_rig (law and plant on the in-process loop, lockstep): the injection goes in
    through the loop's change queue, the estimate comes back (estimate_only: the payload is
    reported, not applied). The floor moves as in config/sim_in_process.yaml (random z,
    0.05 m/s^2): the base accelerometers are an input of the fit (unmeasured, that motion
    refused the run for low coherence, 0.71)."""
    import yaml

    from iso_interfaces.srv import IdentifyPayload

    rig = default_rig()
    file = tmp_path / 'sim_rig.yaml'
    file.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': {
            'clock_mode': 'lockstep', 'wait_for_subscribers': 0,
            'excitation': {'z': {'kind': 'random', 'amplitude': 0.05, 'start_hz': 1.0,
                                 'end_hz': 200.0, 'seed': 1}}}},
        'iso_controller': {'ros__parameters': {'force_limit_n': 50.0}}}))
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                       '--params-file', str(file)])
    probe = LoopProbe(rclpy_context, 1000)
    client = probe.node.create_client(IdentifyPayload, '/iso_controller/identify_payload')
    reply = probe.call(client, IdentifyPayload.Request(peak_force_n=60.0))
    assert not reply.success and 'above force_limit_n' in reply.message, reply.message
    reply = probe.call(client, IdentifyPayload.Request(duration_s=12.0, estimate_only=True))
    assert reply.success, reply.message
    outcome = {}

    def done():
        outcome['reply'] = probe.call(client, IdentifyPayload.Request(result_only=True))
        return outcome['reply'].state in ('estimated', 'refused', 'applied')
    probe.spin_until(done, 300.0, 'identify_payload to finish')
    reply = outcome['reply']
    assert reply.state == 'estimated', reply.message
    assert 'base accelerations measured' in reply.message, reply.message
    np.testing.assert_allclose(reply.natural_frequencies_hz,
                               mechanism_model(rig).natural_frequencies_hz, rtol=0.005)
    assert reply.mass == pytest.approx(rig.mass, rel=0.01)
    com = np.array([reply.center_of_mass.x, reply.center_of_mass.y, reply.center_of_mass.z])
    assert np.linalg.norm(com - rig.center_of_mass) < 1e-3
    probe.spin_until(lambda: probe.status is not None, 10.0, 'status')
    np.testing.assert_allclose(probe.status.natural_frequencies_hz,
                               mechanism_model(rig).natural_frequencies_hz, rtol=1e-9)
    assert sim.poll() is None, sim.tail()
    probe.close()


def test_iso_demo_identification_writes_the_file_and_the_plot(ros_env, tmp_path):
    """iso_demo --rig FILE --runs identification: the simulator runs FILE (a heavier payload,
    its centre of mass 5 mm off), the controller and the estimate the default rig."""
    import json
    import subprocess

    import yaml

    rig = default_rig()
    heavier = rig.with_payload(rig.mass * 1.2, rig.center_of_mass + np.array([0.005, 0, 0]),
                               rig.inertia * 1.2)
    rig_file = tmp_path / 'heavier.yaml'
    rig_file.write_text(yaml.safe_dump(heavier.to_dict()))
    out = tmp_path / 'demo'
    result = subprocess.run(
        [installed_executable('iso_plant_sim', 'iso_demo'), '--rig', str(rig_file),
         '--runs', 'identification', '--identification-s', '12', '--out', str(out)],
        env=ros_env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    document = json.loads((out / 'identification.json').read_text())
    for key in ('natural_frequencies_hz', 'damping_ratios', 'psi', 'mass', 'center_of_mass',
                'inertia'):
        assert key in document and f'{key}_std' in document, key
    frequencies = np.asarray(document['natural_frequencies_hz'])
    assert frequencies.shape == (6,) and np.all(np.diff(frequencies) >= 0)
    assert np.asarray(document['psi']).shape == (6, 6)
    assert np.asarray(document['inertia']).shape == (3, 3)
    np.testing.assert_allclose(frequencies, mechanism_model(heavier).natural_frequencies_hz,
                               rtol=0.005)
    assert document['mass'] == pytest.approx(heavier.mass, rel=0.01)
    assert np.linalg.norm(np.asarray(document['center_of_mass'])
                          - heavier.center_of_mass) < 1e-3
    assert (out / 'identification_frf.png').stat().st_size > 10_000
    assert 'identification: ' in result.stdout


def test_identify_payload_on_a_rig_unlike_its_file_applies_the_modes(
        ros_process, rclpy_context, tmp_path):
    """The simulator runs a rig as built (joints up to 4 mm off the file, legs 20 % stiffer),
    the controller the file. The payload estimate needs the file's joints and stiffness and
    is refused; the modes need only the data: the reply and the file say so, the law is
    built on the identified modes, and it is isotropic on the real rig."""
    import yaml

    from batch_probe import BatchProbe
    from loop_support import (SAMPLE_RATE_HZ, SWEEP_PERIOD_S, as_built, excitation_parameters,
                              identify_window)

    from iso_controller.core.identify import isotropy_spread, modal_sweep
    from iso_controller.core.modal_identification import mode_subspace_agreement
    from iso_controller.core.settings import ControllerSettings
    from iso_interfaces.srv import IdentifyPayload

    model = mechanism_model(default_rig())
    built = as_built(model.rig, 4.0, 1.2, seed=5)
    true_model = mechanism_model(built)
    rig_file = tmp_path / 'as_built.yaml'
    rig_file.write_text(yaml.safe_dump(built.to_dict()))
    params = tmp_path / 'sim_rig.yaml'
    params.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': {'clock_mode': 'lockstep',
                                              'wait_for_subscribers': 1,
                                              'rig_file': str(rig_file)}},
        # no force limit: the sweep below needs more than 50 N on this rig, and a
        # saturated loop is not the law's transmissibility
        'iso_controller': {'ros__parameters': {}}}))
    probe = BatchProbe(rclpy_context)
    try:
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(params)])
        probe.spin_until(lambda: probe.samples() > 1000, 60.0, 'the loop')
        output = tmp_path / 'identified.json'
        reply = probe.call(IdentifyPayload, '/iso_controller/identify_payload',
                           IdentifyPayload.Request(duration_s=12.0, output_file=str(output)))
        assert reply.success, reply.message
        outcome = {}

        def done():
            outcome['reply'] = probe.call(IdentifyPayload, '/iso_controller/identify_payload',
                                          IdentifyPayload.Request(result_only=True))
            return outcome['reply'].state in ('estimated', 'refused', 'applied')
        probe.spin_until(done, 300.0, 'identify_payload to finish')
        reply = outcome['reply']
        print(f'\n  {reply.message}')
        assert reply.state == 'applied' and reply.success, reply.message
        assert reply.modes_passed and not reply.payload_passed
        assert reply.payload_refusal.startswith('non-physical mass matrix'), reply.payload_refusal
        assert reply.model_source == 'identify_payload: identified modes'
        np.testing.assert_allclose(reply.natural_frequencies_hz,
                                   true_model.natural_frequencies_hz, rtol=0.005)
        document = load_identification(output, model)
        assert document['passed'] == {'modes': True, 'payload': False}
        agreement = mode_subspace_agreement(document['psi'], true_model.Psi,
                                            true_model.natural_frequencies_hz)
        assert np.all(agreement >= 0.99), agreement

        # the law on the identified modes, on the rig as built: isotropic
        results = probe.set_parameters('iso_plant_sim', **excitation_parameters(
            modal_sweep(model, SWEEP_PERIOD_S)))
        assert all(r.successful for r in results), [r.reason for r in results]
        start = probe.samples() + int(5 * SAMPLE_RATE_HZ)      # the restarted law settles
        period = int(SWEEP_PERIOD_S * SAMPLE_RATE_HZ)
        probe.spin_until(lambda: probe.samples() >= start + period, 180.0, 'the sweep')
        got = probe.arrays()
    finally:
        probe.close()
    window = slice(start, start + period)
    np.testing.assert_array_equal(got['frame_index'][window],
                                  np.arange(got["frame_index"][start],
                                            got['frame_index'][start] + period))
    assert np.abs(got['command'][window]).max() < 200.0     # linear: no force limit reached
    corner, damping, eta = identify_window(true_model, ControllerSettings(),
                                           got['base_accel'][window],
                                           got['payload_accel'][window])
    print(f'  on the identified modes: corner {np.round(corner, 3)}, damping '
          f'{np.round(damping, 3)}, eta {np.round(eta, 3)}')
    for name, values, design in (('corner', corner, 5.0), ('damping', damping, 1.0),
                                 ('eta', eta, 0.5)):
        assert np.all(np.abs(values / design - 1.0) <= 0.02), (name, values)
        assert isotropy_spread(values) <= 0.02, (name, values)
    assert sim.poll() is None, sim.tail()
