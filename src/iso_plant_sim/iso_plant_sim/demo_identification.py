"""iso_demo --runs identification: an identification session on the simulated rig.

iso_sim_rig (lockstep, in-process loop) runs the simulator on the rig file given with --rig
and the controller on --controller-rig (default: the default rig); iso_record records the
session; this process asks the controller's ~/identify_payload for the estimate
(estimate_only: nothing is applied) and its identification file, then plots the measured
leg-space FRF (H1 from the bag) against the fitted modal model. A payload estimate that is
refused (a simulated rig unlike the controller's file) leaves the modes: they are written
and compared with the simulated rig's all the same.
"""

from __future__ import annotations

import json
import shutil
import time
import types
from pathlib import Path

import numpy as np
import yaml

from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.modal_identification import (fitted_leg_frf, leg_frf_h1,
                                                      mode_subspace_agreement,
                                                      plant_input_output)

__all__ = ['run_identification']

FINAL_STATES = ('estimated', 'applied', 'refused')


def _call(executor, client, request, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            raise RuntimeError(f'service {client.srv_name} did not appear')
        executor.spin_once(timeout_sec=0.1)
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=max(0.1, deadline
                                                                 - time.monotonic()))
    if not future.done():
        raise RuntimeError(f'no reply from {client.srv_name}')
    return future.result()


def _ask_controller(duration_s: float, output_file: Path, progress):
    """~/identify_payload with estimate_only; the final reply."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from iso_interfaces.srv import IdentifyPayload

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('iso_demo_identification', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = node.create_client(IdentifyPayload, '/iso_controller/identify_payload')
        reply = _call(executor, client, IdentifyPayload.Request(
            duration_s=duration_s, estimate_only=True, output_file=str(output_file)), 60.0)
        if not reply.success:
            raise RuntimeError(f'identify_payload did not start: {reply.message}')
        progress(f'  identification: {reply.message}')
        deadline = time.monotonic() + 600.0
        while True:
            reply = _call(executor, client, IdentifyPayload.Request(result_only=True), 30.0)
            if reply.state in FINAL_STATES:
                return reply
            if time.monotonic() > deadline:
                raise RuntimeError(f'identify_payload still {reply.state} after 600 s')
            progress(f'  identification: {reply.state}')
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.1)
    finally:
        rclpy.try_shutdown(context=context)


def _plot(frf, fitted, path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(14, 6.5), sharex=True)
    entries = [(i, i) for i in range(6)] + [(0, 1), (2, 4)]
    for ax, (i, j) in zip(axes.ravel(), entries):
        ax.loglog(frf.frequencies_hz, np.abs(frf.response[:, i, j]), '.', ms=2,
                  color='0.55', label='measured (H1)')
        ax.loglog(frf.frequencies_hz, np.abs(fitted[:, i, j]), '-', lw=1.0, color='C0',
                  label='fitted modal model')
        ax.set_title(f'r{i + 1} / f{j + 1}')
        ax.grid(True, which='both', alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel('frequency (Hz)')
    for ax in axes[:, 0]:
        ax.set_ylabel('|r / f|')
    axes[0, 0].legend(fontsize=8)
    fig.suptitle('leg-space FRF: passive force over actuator force, measured and fitted')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_identification(args, sim_rig, controller_rig, workdir: Path, bag_dir: Path,
                       start_process, recorder, progress) -> dict:
    """Run the session; write <out>/identification.json and <out>/identification_frf.png.

    start_process(cmd, log) and recorder(bag, tag) are the demo's process helpers.
    Returns the identification document (raises RuntimeError if refused).
    """
    from iso_bags import BagError, open_bag, read_sensor_frames

    fs = args.sample_rate_hz
    tag = 'identification'
    params = workdir / f'{tag}_sim_rig.yaml'
    params.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': {
            'clock_mode': 'lockstep', 'sample_rate_hz': fs, 'wait_for_subscribers': 1,
            'rig_file': str(args.rig or '')}},
        'iso_controller': {'ros__parameters': {
            'sample_rate_hz': fs, 'rig_file': str(args.controller_rig or ''),
            'force_limit_n': 50.0}}}))
    bag = bag_dir / tag
    if bag.exists():
        shutil.rmtree(bag)
    output = args.out / 'identification.json'
    processes = []
    try:
        rec = recorder(bag, tag)
        processes.append(rec)
        sim = start_process(['iso_sim_rig', '--ros-args', '--params-file', str(params)],
                            workdir / f'{tag}_sim.log')
        processes.append(sim)
        reply = _ask_controller(args.identification_s, output, progress)
        rec.stop(timeout=30.0)
    finally:
        for proc in reversed(processes):
            proc.stop()
    if reply.state == 'refused':
        raise RuntimeError(f'identification refused: {reply.message}')
    document = json.loads(output.read_text())
    try:
        with open_bag(bag) as reader:
            frames = read_sensor_frames(reader)
    except BagError as error:
        raise RuntimeError(f'identification: {error}') from None
    order = np.unique(frames.sample_index.astype(np.int64), return_index=True)[1]
    u, y = plant_input_output(frames.applied_force[order], frames.leg_force[order])
    band = document['band_hz']
    frf = leg_frf_h1(u, y, fs, segment_s=4.0, band_hz=(band[0], band[1]))
    model = mechanism_model(controller_rig)
    identified = types.SimpleNamespace(
        omega=2 * np.pi * np.asarray(document['natural_frequencies_hz']),
        damping_ratios=np.asarray(document['damping_ratios']),
        psi=np.asarray(document['psi']))
    fitted = fitted_leg_frf(identified, frf.frequencies_hz, model.rig.stiffness,
                            model.c_over_k)
    _plot(frf, fitted, args.out / 'identification_frf.png')
    truth = mechanism_model(sim_rig)
    progress(f'  identification: {reply.message}')
    progress('  frequencies (Hz)   identified '
             + ', '.join(f'{f:.2f}' for f in document['natural_frequencies_hz'])
             + '\n                     simulated  '
             + ', '.join(f'{f:.2f}' for f in truth.natural_frequencies_hz))
    agreement = mode_subspace_agreement(document['psi'], truth.Psi,
                                        truth.natural_frequencies_hz)
    progress('  mode shapes: MAC (a pair: its plane\'s agreement) against the simulated '
             'rig ' + ', '.join(f'{v:.5f}' for v in agreement))
    if not document['passed']['payload']:
        progress(f"  payload refused, the modes kept: {document['payload_refusal']}")
        return document
    progress(f"  mass {document['mass']:.4f} +- {document['mass_std']:.2g} kg (simulated "
             f'{sim_rig.mass:.4f}); centre of mass '
             + str(np.round(np.asarray(document['center_of_mass']) * 1e3, 3).tolist())
             + ' mm (simulated '
             + str(np.round(sim_rig.center_of_mass * 1e3, 3).tolist()) + ' mm)')
    return document
