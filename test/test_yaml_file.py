"""Rig and calibration files: a missing file and one that is not YAML are refused with
the file named and the reason, through the one reader (core/yaml_file.py)."""
import pytest

from iso_controller.core.rig import RigError, load_rig
from iso_daq_bridge.calibration import CalibrationError, load_calibration

LOADERS = [(load_rig, RigError, 'cannot read rig file', 'is not valid YAML'),
           (load_calibration, CalibrationError, 'cannot read', 'not valid YAML')]


@pytest.mark.parametrize('load, error, unreadable, not_yaml', LOADERS)
def test_unreadable_and_invalid_yaml_files_are_named(tmp_path, load, error, unreadable,
                                                     not_yaml):
    missing = tmp_path / 'missing.yaml'
    with pytest.raises(error, match=unreadable) as found:
        load(missing)
    assert 'missing.yaml' in str(found.value)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('legs: [unclosed\n')
    with pytest.raises(error, match=not_yaml) as found:
        load(bad)
    assert 'bad.yaml' in str(found.value)
