"""The loop in a process of its own (core/loop_process.py), without ROS: the lockstep loop
through the loop process equals the offline core loop, a law change crosses bumplessly, and
either side's death is handled (the host sees the loop process die; the loop process stops
when its host dies). Real processes, real shared memory; the IO is the simulated rig.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.loop import ACTION_RUN, LoopRuntime, SampleRecords
from iso_controller.core.loop_process import IORecipe, RemoteLoop
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import (ControllerSettings, build_law, compensates,
                                          replay_seconds, start_controller)
from iso_controller.core.simulate import simulate
from iso_controller.core.simulated_rig import SimulatedRig
from iso_controller.core.supervisor import Supervisor
from iso_plant_sim.sim_io import SimLoopIO

from conftest import assert_process_ends
from test_loop_runtime import DISTURBANCE, RATE     # the same rig, rate and disturbance

SAMPLES = 20000


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


def sim_recipe(samples, clock='lockstep'):
    rig = SimulatedRig(default_rig(), RATE, BaseExcitation(DISTURBANCE, RATE))
    return IORecipe('iso_plant_sim.sim_io:SimLoopIO',
                    {'rig': rig, 'clock': clock, 'max_samples': samples})


def drain_all(remote, timeout_s=60.0):
    """Every record until the loop process ends, in one batch of arrays."""
    parts, end = [], time.monotonic() + timeout_s
    while time.monotonic() < end:
        alive = remote.is_alive()
        batch = remote.records.drain()
        if batch is not None:
            parts.append(batch)
        elif not alive:
            break
        else:
            time.sleep(0.005)
    assert not remote.is_alive(), 'the loop process did not end'
    return {name: np.concatenate([getattr(p, name) for p in parts])
            for name in ('index', 'command', 'payload_accel', 'leg_force', 'action')}


def test_lockstep_through_the_loop_process_equals_the_offline_core_loop(model):
    settings = ControllerSettings()
    remote = RemoteLoop(sim_recipe(SAMPLES), start_controller(model, settings), Supervisor(),
                        RATE, records_capacity=1 << 16, max_samples=SAMPLES)
    remote.start()
    records = drain_all(remote)
    assert remote.error is None, remote.error
    reference = simulate(DiscretePlant(model, RATE), start_controller(model, settings),
                         BaseExcitation(DISTURBANCE, RATE).samples(0, SAMPLES), lifted=False)
    np.testing.assert_array_equal(records['index'], np.arange(SAMPLES))
    for measured, expected in ((records['payload_accel'], reference.payload_accel),
                               (records['leg_force'], reference.sensor_force),
                               (records['command'], reference.command)):
        assert np.max(np.abs(measured - expected)) / np.max(np.abs(expected)) < 1e-9
    assert np.all(records['action'] == ACTION_RUN)
    counters = remote.counters
    assert counters.answered == SAMPLES and counters.missed == 0
    assert remote.records.lost == 0 and not remote.running


def in_thread_switched_at(model, settings, new_law, new_settings, switch_at, samples):
    """The same lockstep loop in a thread, the law changed before sample `switch_at`."""
    io = SimLoopIO(SimulatedRig(default_rig(), RATE, BaseExcitation(DISTURBANCE, RATE)),
                   'lockstep', max_samples=samples)
    runtime = LoopRuntime(io, start_controller(model, settings), Supervisor(),
                          records=SampleRecords(1 << 16))

    class SwitchingIO:
        sample_rate_hz = RATE

        def wait(self, timeout_s):
            if io.rig.index == switch_at:
                runtime.controller.force_limit = float(new_settings.force_limit_n) or None
                runtime.controller.swap_law(new_law, compensates(new_settings),
                                            replay_seconds(new_settings))
            return io.wait(timeout_s)

        def write(self, sample, force, safe):
            return io.write(sample, force, safe)

        @property
        def done(self):
            return io.done

    runtime.io = SwitchingIO()
    runtime.run()
    return runtime.records.drain().command


def test_a_law_change_crosses_into_the_loop_process_bumplessly(model):
    """eta 0.5 -> 0.3 while the loop process runs: the commands are those of the same loop
    switched at that sample in a thread (the change's replay and commit crossed whole)."""
    settings = ControllerSettings()
    new_settings = settings.replace(eta=0.3)
    samples = 3 * SAMPLES
    remote = RemoteLoop(sim_recipe(samples), start_controller(model, settings), Supervisor(),
                        RATE, records_capacity=1 << 17, max_samples=samples)
    remote.start()
    while remote.records.written < SAMPLES:
        time.sleep(0.001)
    new_law = build_law(model, new_settings)
    remote.swap_law(new_law, compensates(new_settings), None, replay_seconds(new_settings))
    live = drain_all(remote)['command']
    assert remote.error is None, remote.error
    unswitched = in_thread_switched_at(model, settings, None, settings, -1, samples)
    departed = np.flatnonzero(np.abs(live - unswitched).max(axis=1) > 1e-9)
    assert departed.size, 'the change never arrived'
    at = int(departed[0])
    assert at >= SAMPLES
    switched = in_thread_switched_at(model, settings, new_law, new_settings, at, samples)
    # (not bit for bit: the loop process replayed the new law's state up to when it
    # prepared it, the thread up to the switch; the two replays' starts, replay_s apart
    # from their ends, leave the slowest poles a trace of ~1e-8 of the command)
    assert np.max(np.abs(live - switched)) < 1e-6 * np.max(np.abs(switched))
    # no jump: the command at the switch is the old law's to well within one sample's step
    typical_step = np.median(np.abs(np.diff(unswitched[at - 1000:at], axis=0)).max(axis=1))
    assert np.abs(live[at] - unswitched[at]).max() < typical_step


def test_killing_the_loop_process_is_reported(model):
    remote = RemoteLoop(sim_recipe(10 ** 9, clock='realtime'),
                        start_controller(model, ControllerSettings()), Supervisor(), RATE)
    remote.start()
    end = time.monotonic() + 20.0
    while remote.counters.answered < 1000 and time.monotonic() < end:
        time.sleep(0.01)
    assert remote.running
    os.kill(remote.pid, signal.SIGKILL)
    remote.join(5.0)
    assert not remote.running and not remote.is_alive()
    assert 'ended unexpectedly (exit code -9)' in remote.error
    assert any('ended unexpectedly' in text for level, text in remote.events
               if level == 'error')


HOST = textwrap.dedent('''
    import sys, time
    from iso_controller.core.loop_process import IORecipe, RemoteLoop
    from iso_controller.core.mechanism import mechanism_model
    from iso_controller.core.rig import default_rig
    from iso_controller.core.settings import ControllerSettings, start_controller
    from iso_controller.core.supervisor import Supervisor
    sys.path.insert(0, sys.argv[1])
    from test_loop_process import sim_recipe, RATE
    remote = RemoteLoop(sim_recipe(10 ** 9, clock='realtime'),
                        start_controller(mechanism_model(default_rig()), ControllerSettings()),
                        Supervisor(), RATE)
    remote.start()
    while remote.counters.answered < 1000:
        time.sleep(0.01)
    print(remote.pid, flush=True)
    time.sleep(600)
''')


def test_the_loop_process_stops_when_its_host_dies():
    host = subprocess.Popen([sys.executable, '-c', HOST, os.path.dirname(__file__)],
                            stdout=subprocess.PIPE, text=True)
    try:
        child = int(host.stdout.readline())
        os.kill(host.pid, signal.SIGKILL)
        host.wait(5.0)
        assert_process_ends(child, 5.0, 'the loop process')
    finally:
        if host.poll() is None:
            host.kill()
