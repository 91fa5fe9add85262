"""The bridge's defaults live in one place: the engine's in BridgeConfig, the node's table
takes them from there, and the shipped config/daq_bridge.yaml (which documents every
parameter) states exactly those values."""
import yaml

from conftest import REPO_ROOT

from iso_daq_bridge.bridge_core import BridgeConfig
from iso_daq_bridge.bridge_node import PARAMETERS


def test_the_node_takes_the_engine_defaults():
    engine = BridgeConfig()
    for name in ('sample_rate_hz', 'watchdog_samples', 'slew_limit_v_per_s',
                 'late_threshold_s', 'command_timeout_s', 'stamp_source', 'stamp_offset_ns',
                 'sequence_jump_samples'):
        assert PARAMETERS[name].default == getattr(engine, name), name


def test_the_shipped_bridge_config_states_the_defaults():
    shipped = yaml.safe_load((REPO_ROOT / 'config' / 'daq_bridge.yaml').read_text())
    values = shipped['iso_daq_bridge']['ros__parameters']
    assert set(values) == set(PARAMETERS)
    for name, spec in PARAMETERS.items():
        assert values[name] == spec.default, (name, values[name], spec.default)
