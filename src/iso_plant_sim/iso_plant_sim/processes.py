"""A node started as a process of its own, as `ros2 run` would: for the demo, the
benchmarks and the tests (plain Python, no ROS import).

Each process gets a new session, so its process group is its own (pgid = pid), and stop()
signals only that group: SIGINT, then SIGKILL to whatever of the group is still there (a
child the leader left behind, or a leader that ignored SIGINT). Output goes to a log file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

__all__ = ['NodeProcess']


class NodeProcess:
    """`cmd` started with `env` (None: this process's environment) and output to log_path."""

    def __init__(self, cmd, log_path, env=None, cwd=None, name: str | None = None):
        self.cmd = [str(c) for c in cmd]
        self.name = name or Path(self.cmd[0]).name
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen(self.cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                      stdout=self._log, stderr=subprocess.STDOUT,
                                      start_new_session=True)
        self.pid = self.popen.pid

    def poll(self):
        return self.popen.poll()

    @property
    def returncode(self):
        return self.popen.returncode

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def tail(self, lines: int = 15) -> str:
        return '\n'.join(self.output().splitlines()[-lines:])

    def wait_for_output(self, text: str, timeout: float = 15.0) -> None:
        """Wait until `text` appears in the output; TimeoutError if the process dies first
        or the time runs out."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.poll() is not None:
                break
            time.sleep(0.05)
        raise TimeoutError(f'{self.name}: {text!r} not seen in {timeout:g} s (exit code '
                           f'{self.poll()}); output:\n{self.output()[-3000:]}')

    def signal_group(self, sig) -> bool:
        """Send `sig` to the process group; False if it is gone."""
        try:
            os.killpg(self.pid, sig)
            return True
        except ProcessLookupError:
            return False

    def stop(self, timeout: float = 5.0):
        """SIGINT to the group, SIGKILL to what is left after `timeout`. The exit code."""
        if self.signal_group(signal.SIGINT):
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
            self.signal_group(signal.SIGKILL)
        self.popen.wait()
        self._log.close()
        return self.popen.returncode
