"""The long free-running run (issue 6), short: 25 s of config/sim_realtime.yaml (1 kHz,
controller on sensor_frame, force-limited so late commands cannot make the loop diverge).

Asserts what must not depend on the machine's speed: no memory growth per process between
the warm-up (5 s) and the end, every sample published, both processes alive to the end,
and the loop closed from the first third to the last. Missed samples and the latency at a
subscriber on actuator_command in this process are reported (-rA shows them), not
asserted: they depend on the load. bench/bench_long_run.py
is the full-length version; both run run_harness.long_run.
"""
from __future__ import annotations

import pytest

from conftest import installed_executable
from run_harness import RATE_HZ, CommandProbe, Monitor, long_run

SECONDS = 25.0
WARMUP = 5.0


@pytest.fixture
def monitor():
    mon = Monitor('long_run_test', events_executor=True)
    yield mon
    mon.close()


def test_long_run_short_no_growth(ros_process, monitor, capsys):
    probe = CommandProbe(monitor.node, int(SECONDS * RATE_HZ) + 5000)
    exes = {'sim': installed_executable('iso_plant_sim', 'iso_plant_sim'),
            'controller': installed_executable('iso_controller', 'iso_controller_node')}
    result = long_run(ros_process, exes, SECONDS, monitor, warmup=WARMUP, probe=probe)
    done = result['done']
    first, last = result['blocks'][0], result['blocks'][-1]
    with capsys.disabled():
        print(f'\nlong run {SECONDS:g} s: RSS growth sim {result["rss_growth"]["sim"]:+.2f} MB, '
              f'controller {result["rss_growth"]["controller"]:+.2f} MB; published '
              f'{done["published"]:.0f}, missing {done["missing"]:.0f}, late {done["late"]:.0f}, '
              f'watchdog trips {done.get("watchdog_trips", 0):.0f}; probe p50 first/last third '
              f'{first.get("probe_p50", float("nan")):.3f}/'
              f'{last.get("probe_p50", float("nan")):.3f} ms')

    assert result['sim_exit'] == 0, 'the simulator did not finish its run cleanly'
    assert result['controller_alive'], 'the controller died during the run'
    assert result['controller_alive_at_last_sample']
    assert result['memory'][-1, 0] >= SECONDS - 3.0, 'memory not sampled up to the end'
    assert done['samples'] == result['expected_samples']
    assert done['published'] == result['expected_samples'], 'the simulator skipped samples'
    for name, growth in result['rss_growth'].items():
        assert growth < 5.0, f'{name}: RSS grew {growth:.2f} MB after the warm-up'
    # the loop closed: commands came back over the whole run
    assert first.get('probe_n', 0) > 0 and last.get('probe_n', 0) > 0, result['blocks']
    # The latency is reported above, not asserted: the machine's load moves it by 10x and
    # more (a loaded 2-core machine fills the 1000-deep queues: a second at 1 kHz), and
    # bench/bench_long_run.py measures it.
