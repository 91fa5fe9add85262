"""The measurement harness shared by the benchmarks (bench/) and the tests that run the
same measurements short (test_long_run_short.py): process figures from /proc, the
simulator's JSON run summary, an orchestrating node (Monitor) and the long free-running
run of config/sim_realtime.yaml (long_run). Benchmarks import it from here; no test
imports bench/.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent.parent
CONFIG = REPO_ROOT / 'config'
CLK_TCK = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')
SIM_STATUS_NAME = 'iso_plant_sim: loop'


def wait_for_output(proc, text, timeout=30.0):
    """proc.wait_for_output, its timeout as the RuntimeError the bench reports per run."""
    try:
        proc.wait_for_output(text, timeout)
    except TimeoutError as error:
        raise RuntimeError(str(error)) from None


# -- /proc ------------------------------------------------------------------------------------
def cpu_seconds(pid):
    """utime + stime of a process, s (None once it has gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # fields 14, 15 of stat(5)


def rss_mb(pid):
    """VmRSS of a process, MB (None once it has gone)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def load_text():
    one, five, fifteen = os.getloadavg()
    return f'load average {one:.2f}, {five:.2f}, {fifteen:.2f} ({os.cpu_count()} cores)'


# -- the simulator's figures -----------------------------------------------------------------
def summary_file() -> Path:
    """A fresh path for the simulator's JSON run summary (its summary_file parameter)."""
    return Path(tempfile.mkdtemp(prefix='iso_bench_')) / 'sim_summary.json'


def read_summary(path):
    """The simulator's run summary (None if it wrote none: the run did not finish)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


class Monitor:
    """The orchestrator's node: the simulator's /diagnostics (1 Hz) and controller/status
    (10 Hz); nothing on the per-sample topics, so it adds no per-sample work."""

    def __init__(self, name='loop_bench', events_executor=False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from iso_controller import topics
        from iso_interfaces.msg import ControllerStatus
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        if events_executor:            # cheaper per message (bench_long_run's probe)
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_diags = []       # (monotonic receive time, {key: value})
        self.status = None
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
                                      self._on_diag, 50)
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS_TOPIC,
                                      self._on_status, 10)

    def _on_diag(self, msg):
        now = time.monotonic()
        for status in msg.status:
            if status.name == SIM_STATUS_NAME:
                values = {}
                for kv in status.values:
                    try:
                        values[kv.key] = float(kv.value)
                    except ValueError:
                        values[kv.key] = kv.value
                self.sim_diags.append((now, values))

    def _on_status(self, msg):
        self.status = msg

    def reset(self):
        self.sim_diags = []
        self.status = None

    def spin_for(self, seconds, every=None, period=0.25):
        """Serve callbacks for `seconds`; call every() each `period` s (False stops)."""
        end = time.monotonic() + seconds
        next_call = time.monotonic()
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))
            if every is not None and time.monotonic() >= next_call:
                next_call += period
                if every() is False:
                    return False
        return True

    def first_diag_after(self, sample):
        for t, values in self.sim_diags:
            if values.get('sample', 0) >= sample:
                return t, values
        return None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


RATE_HZ = 1000.0            # config/sim_realtime.yaml


class CommandProbe:
    """Arrival time (CLOCK_REALTIME ns) of each ActuatorCommand against its sample stamp."""

    def __init__(self, node, capacity):
        from iso_controller import topics
        from iso_interfaces.msg import ActuatorCommand
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.stamp_ns = np.zeros(capacity, dtype=np.int64)
        self.recv_ns = np.zeros(capacity, dtype=np.int64)
        self.count = 0
        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, qos)

    def _on_command(self, msg):
        i = self.count
        if i < self.stamp_ns.size:
            self.recv_ns[i] = time.time_ns()
            self.stamp_ns[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.count = i + 1

    def latency_ms(self, t0_ns, t1_ns):
        """Latencies (ms) of the commands for samples stamped in [t0_ns, t1_ns)."""
        s, r = self.stamp_ns[:self.count], self.recv_ns[:self.count]
        keep = (s >= t0_ns) & (s < t1_ns)
        return (r[keep] - s[keep]) / 1e6


def long_run(start, exes, seconds, monitor, warmup=5.0, force_limit=50.0, probe=None,
             block_s=None, progress=None):
    """Run the free-running loop for `seconds` and return its figures (a dict).

    start(cmd, name) starts a process and returns an object with pid, poll(), output(),
    stop() (bench_loop.bench_process, or the tests' ros_process fixture); exes = {'sim': path,
    'controller': path}; monitor = Monitor; probe = CommandProbe or None.
    """
    if block_s is None:
        block_s = 60.0 if seconds >= 120 else seconds / 3.0
    controller = start([exes['controller'], '--ros-args', '--params-file',
                        CONFIG / 'sim_realtime.yaml',
                        '-p', f'force_limit_n:={float(force_limit)!r}'], 'iso_controller_node')
    wait_for_output(controller, 'control of rig')
    summary = summary_file()
    sim = start([exes['sim'], '--ros-args', '--params-file', CONFIG / 'sim_realtime.yaml',
                 '-p', f'duration_s:={float(seconds)!r}',
                 '-p', 'wait_for_subscribers:=1', '-p', f'summary_file:={summary}'],
                'iso_plant_sim')
    wait_for_output(sim, 'realtime simulation')
    memory = []            # (s since the first sample, sim MB, controller MB)
    cpu0 = {}
    state = {'first': None, 'next_rss': 0.0, 'alive_at_end': None}

    def tick():
        now = time.monotonic()
        if state['first'] is None:
            if not monitor.sim_diags:
                return sim.poll() is None
            # the first diagnostics message comes 1 s into the sampling
            state['first'] = monitor.sim_diags[0][0] - monitor.sim_diags[0][1]['sample'] / RATE_HZ
        if now >= state['next_rss']:
            state['next_rss'] = now + 1.0
            s, c = rss_mb(sim.pid), rss_mb(controller.pid)
            if s is not None and c is not None and sim.poll() is None:
                memory.append((now - state['first'], s, c))
                state['alive_at_end'] = controller.poll() is None
                if not cpu0 and now - state['first'] >= warmup:
                    cpu0.update(t=now, sim=cpu_seconds(sim.pid), ctrl=cpu_seconds(controller.pid))
                if cpu0:
                    cpu0.update(t1=now, sim1=cpu_seconds(sim.pid) or cpu0['sim'],
                                ctrl1=cpu_seconds(controller.pid) or cpu0['ctrl'])
                if progress is not None:
                    progress(memory[-1])
        return sim.poll() is None

    monitor.spin_for(seconds + 90.0, tick, period=0.1)
    monitor.spin_for(0.5)
    controller_alive = controller.poll() is None
    sim_rc = sim.poll()
    sim_log = sim.output()
    sim.stop()
    controller.stop()
    done = read_summary(summary)
    if done is None or not memory:
        raise RuntimeError(f'long run incomplete (simulator exit {sim_rc}):\n{sim_log[-3000:]}')

    mem = np.array(memory)
    after_warmup = mem[np.searchsorted(mem[:, 0], warmup)] if mem[-1, 0] >= warmup else mem[0]
    diags = [(t - state['first'], v) for t, v in monitor.sim_diags]
    blocks = []
    edges = np.arange(0.0, seconds + 1e-9, block_s)
    if edges[-1] < seconds - 1e-6:
        edges = np.append(edges, seconds)
    prev = {'missing': 0.0, 'late': 0.0}
    # the stamps are start + n / rate (CLOCK_REALTIME); the smallest answered is ~sample 0
    origin_ns = int(probe.stamp_ns[:probe.count].min()) if probe is not None and probe.count \
        else 0
    for b0, b1 in zip(edges[:-1], edges[1:]):
        inside = [v for _, v in diags if b0 * RATE_HZ < v['sample'] <= b1 * RATE_HZ + 1]
        last = inside[-1] if inside else None
        if b1 >= seconds - 1e-6:                  # the run's end: the done line's figures
            last = {**(last or {}), **{k: v for k, v in done.items()},
                    'latency_p50_ms': done.get('latency_p50_ms', float('nan')),
                    'latency_p99_ms': done.get('latency_p99_ms', float('nan'))}
        block = {'t0': b0, 't1': b1}
        if last is not None:
            block.update(p50=last.get('latency_p50_ms', float('nan')),
                         p99=last.get('latency_p99_ms', float('nan')),
                         missing=last['missing'] - prev['missing'],
                         late=last['late'] - prev['late'])
            prev = {'missing': last['missing'], 'late': last['late']}
        m = mem[(mem[:, 0] > b0) & (mem[:, 0] <= b1)]
        if m.size:
            block.update(rss_sim=m[-1, 1], rss_ctrl=m[-1, 2])
        if probe is not None and probe.count:
            lat = probe.latency_ms(origin_ns + int(b0 * 1e9), origin_ns + int(b1 * 1e9))
            if lat.size:
                block.update(probe_p50=float(np.median(lat)),
                             probe_p99=float(np.percentile(lat, 99)), probe_n=int(lat.size))
        blocks.append(block)
    wall = cpu0.get('t1', 0) - cpu0.get('t', 0)
    return {
        'seconds': seconds, 'warmup': warmup, 'force_limit': force_limit, 'done': done,
        'expected_samples': int(round(seconds * RATE_HZ)),
        'rss_warmup': {'sim': after_warmup[1], 'controller': after_warmup[2]},
        'rss_end': {'sim': mem[-1, 1], 'controller': mem[-1, 2]},
        'rss_growth': {'sim': mem[-1, 1] - after_warmup[1],
                       'controller': mem[-1, 2] - after_warmup[2]},
        'memory': mem, 'blocks': blocks,
        'cpu': {'sim': 100 * (cpu0['sim1'] - cpu0['sim']) / wall,
                'controller': 100 * (cpu0['ctrl1'] - cpu0['ctrl']) / wall} if wall > 0 else {},
        'sim_exit': sim_rc, 'controller_alive': controller_alive,
        'controller_alive_at_last_sample': state['alive_at_end'],
    }


