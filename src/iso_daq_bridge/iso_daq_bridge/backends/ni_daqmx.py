"""NI-DAQmx backend: hardware-timed single-point AI/AO (e.g. NI PCI-6229 boards).

NOT RUN ON HARDWARE. The channel plan and the scaling are tested without a device; the
task calls follow NI's nidaqmx Python API but have never met a board (see docs/daq_bridge.md).

Plan (from the calibration's daq_channel fields):
  * all analog inputs on one device, one AI task, hardware-timed single point (HWTSP) at
    the sample rate; each read returns one sample per channel, in calibration order;
  * outputs grouped by device, one AO task per device (a PCI-6229 has 4 analog outputs, so
    six legs need two boards, or another device with 6+ outputs), each clocked by the AI
    sample clock (`/<ai device>/ai/SampleClock`; a second board gets it over RTSI, which
    needs an RTSI cable and the devices registered in NI MAX);
  * sequence = samples read since start, timestamp = sequence / rate (the board's clock).

`nidaqmx` is imported only in open(): the bridge runs without it for every other backend.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time

import numpy as np

from .. import protocol
from ..calibration import Calibration
from . import BackendError

__all__ = ['NiChannelPlan', 'NiDaqmxBackend', 'parse_channel']

_CHANNEL = re.compile(r'^/?(?P<device>[A-Za-z0-9_]+)/(?P<kind>ai|ao)(?P<index>\d+)$')
TERMINAL_CONFIGS = ('RSE', 'NRSE', 'DIFF', 'DEFAULT', 'PSEUDO_DIFF')


def parse_channel(text: str, kind: str, where: str):
    """'Dev1/ai3' -> ('Dev1', 3); BackendError naming `where` if it is not a `kind` channel."""
    match = _CHANNEL.match(text or '')
    if not match or match.group('kind') != kind:
        raise BackendError(f'nidaqmx: {where}: daq_channel {text!r} is not a physical '
                           f'{kind} channel like Dev1/{kind}0')
    return match.group('device'), int(match.group('index'))


@dataclasses.dataclass(frozen=True)
class NiChannelPlan:
    """Which physical channel carries what, and with which range (V).

    ai: [(physical, min_v, max_v)] in calibration input order, all on ai_device.
    ao: {device: [(output index, physical, min_v, max_v)]} per AO task.
    """

    ai_device: str
    ai: tuple
    ao: dict

    @classmethod
    def from_calibration(cls, calibration: Calibration, ao_channels_per_device: int = 4,
                         ai_channels_per_device: int = 32) -> 'NiChannelPlan':
        ai, devices, seen = [], set(), set()
        for c in calibration.inputs:
            device, index = parse_channel(c.daq_channel, 'ai', f'input {c.name}')
            if (device, index) in seen:
                raise BackendError(f'nidaqmx: input {c.name}: {c.daq_channel} is used twice')
            if index >= ai_channels_per_device:
                raise BackendError(f'nidaqmx: input {c.name}: {c.daq_channel} beyond the '
                                   f'{ai_channels_per_device} inputs of the device')
            seen.add((device, index))
            devices.add(device)
            ai.append((f'{device}/ai{index}', -c.range_v, c.range_v))
        if len(devices) != 1:
            raise BackendError(f'nidaqmx: all inputs must be on one device (one hardware-'
                               f'timed task), got {sorted(devices)}')
        ao: dict = {}
        seen = set()
        for i, o in enumerate(calibration.outputs):
            device, index = parse_channel(o.daq_channel, 'ao', f'output {o.name}')
            if (device, index) in seen:
                raise BackendError(f'nidaqmx: output {o.name}: {o.daq_channel} is used twice')
            if index >= ao_channels_per_device:
                raise BackendError(
                    f'nidaqmx: output {o.name}: {o.daq_channel}: the device has only '
                    f'{ao_channels_per_device} analog outputs (a PCI-6229 has 4); put the '
                    'remaining legs on a second board (e.g. Dev2/ao0)')
            seen.add((device, index))
            ao.setdefault(device, []).append((i, f'{device}/ao{index}', *o.range_v))
        return cls(devices.pop(), tuple(ai), ao)

    def split_outputs(self, volts) -> dict:
        """Output volts (calibration order) -> {device: [volts in that task's order]}."""
        volts = np.asarray(volts, dtype=float)
        return {device: [float(volts[i]) for i, *_ in chans] for device, chans in self.ao.items()}


class NiDaqmxBackend:
    """Hardware-timed single-point loop on NI-DAQmx boards."""

    def __init__(self, calibration: Calibration, sample_rate_hz: float,
                 terminal_config: str = 'RSE', ao_channels_per_device: int = 4):
        if terminal_config not in TERMINAL_CONFIGS:
            raise BackendError(f'nidaqmx: terminal_config must be one of '
                               f'{list(TERMINAL_CONFIGS)}, got {terminal_config!r}')
        self.plan = NiChannelPlan.from_calibration(calibration, ao_channels_per_device)
        self.sample_rate_hz = float(sample_rate_hz)
        self.terminal_config = terminal_config
        self.session = int.from_bytes(os.urandom(4), 'little')
        self.sequence = 0
        self._ai = None
        self._ao = {}
        self.late_samples = 0

    def describe(self) -> str:
        outs = ', '.join(f'{d}: {len(c)} AO' for d, c in self.plan.ao.items())
        return (f'nidaqmx {self.plan.ai_device}: {len(self.plan.ai)} AI, {outs}, '
                f'HWTSP at {self.sample_rate_hz:g} Hz')

    def open(self) -> None:
        try:
            import nidaqmx
            from nidaqmx.constants import AcquisitionType, TerminalConfiguration
        except ImportError as exc:
            raise BackendError(f'nidaqmx: the Python package nidaqmx is not installed '
                               f'({exc}); install it and NI-DAQmx itself') from None
        try:
            self._open(nidaqmx, AcquisitionType, TerminalConfiguration)
        except Exception as exc:   # the driver's errors come in several classes
            self.close()
            name = type(exc).__name__
            if 'NotFound' in name or 'not found' in str(exc).lower() \
                    or 'not installed' in str(exc).lower():
                raise BackendError(
                    'nidaqmx: the NI-DAQmx driver is not installed or not found on this '
                    'machine (the nidaqmx Python package is only its API); install NI-DAQmx '
                    f'for Linux, or use backend:=udp. Driver said: {name}') from None
            raise BackendError(f'nidaqmx: cannot configure the tasks: {name}: {exc}') from None

    def _open(self, nidaqmx, acquisition, terminal):
        ai = nidaqmx.Task('iso_daq_bridge_ai')
        self._ai = ai
        for physical, low, high in self.plan.ai:
            ai.ai_channels.add_ai_voltage_chan(
                physical, min_val=low, max_val=high,
                terminal_config=getattr(terminal, self.terminal_config))
        ai.timing.cfg_samp_clk_timing(self.sample_rate_hz,
                                      sample_mode=acquisition.HW_TIMED_SINGLE_POINT)
        clock = f'/{self.plan.ai_device}/ai/SampleClock'
        for device, chans in self.plan.ao.items():
            ao = nidaqmx.Task(f'iso_daq_bridge_ao_{device}')
            self._ao[device] = ao
            for _i, physical, low, high in chans:
                ao.ao_channels.add_ao_voltage_chan(physical, min_val=low, max_val=high)
            ao.timing.cfg_samp_clk_timing(self.sample_rate_hz, source=clock,
                                          sample_mode=acquisition.HW_TIMED_SINGLE_POINT)
            ao.write([0.0] * len(chans))
            ao.start()
        ai.start()

    def poll(self, timeout_s: float):
        """Wait for the next sample clock and read one sample of every input."""
        if self._ai.wait_for_next_sample_clock():
            self.late_samples += 1
        values = np.asarray(self._ai.read(), dtype=float).ravel()
        arrival = time.time_ns()
        frame = protocol.SensorFrame(self.sequence,
                                     int(round(self.sequence * 1e9 / self.sample_rate_hz)),
                                     values, self.session, 0)
        self.sequence += 1
        return [(frame, arrival)]

    def write(self, output, counter: int) -> bool:
        for device, volts in self.plan.split_outputs(output.volts).items():
            self._ao[device].write(volts)
        return True

    def close(self) -> None:
        for task in [self._ai, *self._ao.values()]:
            if task is None:
                continue
            try:
                task.close()
            except Exception:
                pass
        self._ai, self._ao = None, {}
