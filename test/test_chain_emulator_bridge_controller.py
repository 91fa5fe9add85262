"""The full rig chain, iso_rig_emulator <-> iso_daq_bridge <-> iso_controller_node (three
processes, real UDP on 127.0.0.1, real DDS on loopback), gives the same closed-loop
transmissibility as the simulator path iso_plant_sim <-> iso_controller_node, per mode,
within 1 dB from 1 to 100 Hz, at the default design (eta 0.5, corner 5 Hz, damping 1).

Mode of operation: lockstep at 5 kHz in both paths. Lockstep makes both runs deterministic
(a sample waits for its answer, whatever the machine's load) and 5 kHz keeps the chain's
10 000 samples to about 20 s; the design and the timing below do not depend on the rate
(RATE_HZ is the only constant to change for 10 kHz).

Sample timing, the same in both paths (so the controller runs with loop_delay_samples 0 in
both):
  * iso_plant_sim (core/simulated_rig.py): sample n carries f_s[n] = f[n-1] - r[n] and the
    plate accelerations over the interval ending at t_n; the command answering n is held
    over [t_n, t_n+1); sample n+1 is computed only after it arrived.
  * iso_rig_emulator --mode lockstep (the same core stepper, SimulatedRig): the
    frame of sample n carries the same quantities as raw volts; the command frame answering
    n is applied over [t_n, t_n+1); frame n+1 is sent only after it arrived.
  * iso_daq_bridge in between adds no sample: it publishes frame n with stamp t_n (the
    frame's timestamp) and sample_index n, and answers n with the controller's command
    stamped t_n. It is run with bias_window_samples 0 (the emulator's offsets are the
    calibration file's, so sample 0 is published and both runs start at t = 0) and
    command_timeout_s 0 (no HOLD answer of its own: a slow controller only delays the
    run). A lockstep frame resent before it was answered is published again, so a
    controller that missed it on DDS answers it (bridge_core.BridgeEngine.on_sensor).
This is checked, not only stated: the emulator's log shows every sample answered by a
command of the controller's (no HOLD, BIAS, WATCHDOG or SAFE flag) and the force applied
over [t_n, t_n+1) equal to the controller's command for sample n.

Both paths get the same base excitation (a periodic sweep 0-250 Hz of period 1 s along the
base direction that excites every mode equally) from the core's BaseExcitation, a function
of the absolute sample index. The transmissibility of each mode is identified over the
second period (core.identify.periodic_modal_transmissibility: 1 Hz resolution). The only
difference between the paths is float32 on the wire (sensor volts, output volts), hence the
1 dB criterion (measured: < 0.01 dB). The sample records agree to < 1e-3 of full scale
(measured 4e-4): the leg force sensor reads the small difference (0.14 N) between the
actuator's ~80 N and the leg's reaction, so the float32 rounding of the command volts
(~5e-6 N) shows there, and in the payload motion it drives, well above float32's 6e-8.
"""
from __future__ import annotations

import numpy as np

from conftest import installed_executable, start_udp_bridge
from loop_support import excitation_parameters, write_params
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.identify import modal_sweep, periodic_modal_transmissibility
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig

RATE_HZ = 5000.0
PERIOD = int(RATE_HZ)           # sweep period 1 s: harmonics every 1 Hz
SAMPLES = 2 * PERIOD            # one period to settle, one to identify
BAND_HZ = (1.0, 100.0)
TOLERANCE_DB = 1.0


def sweep_axes(model, peak=0.05):
    return modal_sweep(model, PERIOD / RATE_HZ, peak=peak)


def start_controller(ros_process):
    proc = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                        '--ros-args', '-p', 'input:=frame', '-p', f'sample_rate_hz:={RATE_HZ}',
                        '-p', 'loop_delay_samples:=0'], name='controller')
    proc.wait_for_output('control of rig', timeout=30.0)
    return proc


def record(probe, timeout=120.0):
    probe.wait_for_sample(SAMPLES - 1, timeout=timeout)
    probe.spin_until(lambda: not np.isnan(probe.command[SAMPLES - 1, 0]), 20.0,
                     'the last command')
    return {name: getattr(probe, name).copy()
            for name in ('leg_force', 'base_accel', 'payload_accel', 'command')}


def run_simulator_path(ros_process, context, tmp_path, axes):
    probe = LoopProbe(context, SAMPLES, name='probe_sim', sample_rate_hz=RATE_HZ)
    try:
        controller = start_controller(ros_process)
        probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
        params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
            'sample_rate_hz': RATE_HZ, 'duration_s': SAMPLES / RATE_HZ,
            'wait_for_subscribers': 2, 'publish_legs': False, 'publish_imu': False,
            'clock_every': 0, **excitation_parameters(axes)})
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                           '--ros-args', '--params-file', str(params)], name='sim')
        data = record(probe)
        assert sim.popen.wait(timeout=20.0) == 0, sim.output()
        assert controller.poll() is None, controller.output()
        controller.stop()
        sim.stop()
        return data
    finally:
        probe.close()


def run_chain(ros_process, context, tmp_path, axes):
    probe = LoopProbe(context, SAMPLES, name='probe_chain', sample_rate_hz=RATE_HZ)
    try:
        controller = start_controller(ros_process)
        bridge, port = start_udp_bridge(ros_process, '-p', f'sample_rate_hz:={RATE_HZ}',
                                        '-p', 'bias_window_samples:=0',
                                        '-p', 'command_timeout_s:=0.0',
                                        '-p', 'publish_standard_topics:=false', name='bridge')
        # the graph is matched: the bridge sees the controller's commands, the controller
        # and this probe see the bridge's samples (a sample lost anyway is resent)
        probe.spin_until(lambda: probe.node.count_subscribers(topics.SENSOR_FRAME_TOPIC) >= 2
                         and probe.node.count_publishers(topics.SENSOR_FRAME_TOPIC) >= 1
                         and probe.node.count_subscribers(topics.ACTUATOR_COMMAND_TOPIC) >= 2,
                         20.0, 'the bridge and the controller on the graph')
        probe.spin_for(1.0)
        excitation = tmp_path / 'excitation.yaml'
        write_excitation(excitation, axes)
        log = tmp_path / 'emulator.npz'
        emulator = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                                '--mode', 'lockstep', '--rate-hz', str(RATE_HZ),
                                '--samples', str(SAMPLES), '--bridge-port', str(port),
                                '--excitation-file', str(excitation), '--log', str(log)],
                               name='emulator')
        data = record(probe)
        assert emulator.popen.wait(timeout=20.0) == 0, emulator.output()
        assert bridge.poll() is None, bridge.output()
        assert controller.poll() is None, controller.output()
        data['log'] = dict(np.load(log))
        return data
    finally:
        probe.close()


def write_excitation(path, axes):
    import yaml
    fields = ('kind', 'amplitude', 'frequency_hz', 'start_hz', 'end_hz', 'duration_s',
              'step_time_s', 'seed')
    path.write_text(yaml.safe_dump({axis: {f: getattr(spec, f) for f in fields}
                                    for axis, spec in axes.items()}))


def transmissibility(model, data):
    f, t = periodic_modal_transmissibility(model, data['base_accel'][PERIOD:],
                                           data['payload_accel'][PERIOD:], RATE_HZ, PERIOD)
    keep = (f >= BAND_HZ[0]) & (f <= BAND_HZ[1])
    return f[keep], t[keep]


def relative_error(measured, reference):
    return float(np.max(np.abs(measured - reference)) / np.max(np.abs(reference)))


def test_chain_equals_simulator_path(ros_process, rclpy_context, tmp_path):
    model = mechanism_model(default_rig())
    axes = sweep_axes(model)
    sim = run_simulator_path(ros_process, rclpy_context, tmp_path, axes)
    chain = run_chain(ros_process, rclpy_context, tmp_path, axes)

    for name, data in (('simulator path', sim), ('chain', chain)):
        for key in ('leg_force', 'base_accel', 'payload_accel', 'command'):
            assert not np.isnan(data[key]).any(), f'{name}: samples of {key} missing'

    # the same sample timing: every sample answered by the controller, no bridge-made answer,
    # and the command answering n applied over [t_n, t_n+1)
    log = chain['log']
    assert log['sequence'].tolist() == list(range(SAMPLES))
    assert log['answered'].all()
    assert np.all(log['flags'] == 0), np.unique(log['flags'])
    scale = np.max(np.abs(sim['command']))
    assert scale > 1.0, 'the loop did nothing'
    np.testing.assert_allclose(log['applied_force'], chain['command'], rtol=0,
                               atol=1e-5 * scale)

    # the records agree sample by sample (float32 on the wire is all that differs)
    errors = {key: relative_error(chain[key], sim[key])
              for key in ('leg_force', 'base_accel', 'payload_accel', 'command')}
    print('chain vs simulator path, max error / full scale:', errors)
    assert max(errors.values()) < 1e-3, errors

    f, t_sim = transmissibility(model, sim)
    _, t_chain = transmissibility(model, chain)
    assert f[0] == BAND_HZ[0] and f[-1] == BAND_HZ[1] and len(f) == 100
    db_sim = 20 * np.log10(np.abs(t_sim))
    db_chain = 20 * np.log10(np.abs(t_chain))
    difference = np.abs(db_chain - db_sim)
    print('max |dB difference| per mode:', difference.max(axis=0).round(5).tolist())
    print('|T| dB at 1/5/10/50/100 Hz per mode (chain):',
          db_chain[[0, 4, 9, 49, 99]].round(2).T.tolist())
    assert np.all(np.isfinite(difference))
    assert np.all(difference.max(axis=0) < TOLERANCE_DB), difference.max(axis=0)
    # and it is the isolating loop, not two equal open loops: about -20 dB at 10 Hz (eq. 27:
    # eta 0.5, corner 5 Hz, damping 1), against > 0 dB open loop below the 42 Hz modes
    assert np.all(db_chain[9] < -15.0) and np.all(db_sim[9] < -15.0), db_chain[9]
