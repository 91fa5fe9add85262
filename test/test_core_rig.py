"""Rig files: the default loads; every invalid rig is refused with the field and the fix."""

import copy

import numpy as np
import pytest
import yaml

from iso_controller.core.rig import RigError, default_rig, default_rig_path, load_rig, rig_from_dict


@pytest.fixture()
def rig_dict():
    return yaml.safe_load(default_rig_path().read_text())


def refused(data, fragment):
    with pytest.raises(RigError) as info:
        rig_from_dict(data)
    assert fragment in str(info.value), str(info.value)
    return str(info.value)


def test_default_rig_loads_with_its_values():
    rig = default_rig()
    assert rig.stiffness == 3.033e6 and rig.damping == 100.0 and rig.mass == 14.25
    np.testing.assert_allclose(np.linalg.norm(rig.base_joints[:, :2], axis=1), 0.150)
    np.testing.assert_allclose(np.linalg.norm(rig.payload_joints[:, :2], axis=1), 0.100)
    assert rig.c_over_k == pytest.approx(3.297e-5, rel=1e-3)


def test_yaml_1_1_exponent_strings_are_read_as_numbers(rig_dict):
    rig_dict['legs']['stiffness'] = '3.033e6'        # PyYAML reads this as a string
    assert rig_from_dict(rig_dict).stiffness == 3.033e6


@pytest.mark.parametrize('section, key, value, fragment', [
    ('legs', 'base_joints', [[0, 0, 0]] * 5,
     "'legs.base_joints' has shape (5, 3), expected (6, 3)"),
    ('legs', 'payload_joints', [[0, 0]] * 6, "'legs.payload_joints' has shape (6, 2)"),
    ('legs', 'stiffness', 0.0, "'legs.stiffness' must be positive"),
    ('legs', 'stiffness', -3e6, "'legs.stiffness' must be positive"),
    ('legs', 'stiffness', 'stiff', "'legs.stiffness' must be a number in N/m"),
    ('legs', 'damping', -1.0, "'legs.damping' must be finite and >= 0"),
    ('payload', 'mass', 0.0, "'payload.mass' must be positive"),
    ('payload', 'mass', float('nan'), "'payload.mass' must be positive and finite"),
    ('payload', 'center_of_mass', [0, 0], "'payload.center_of_mass' must be three finite"),
    ('payload', 'center_of_mass', [0, 0, 50.0], 'more than 10 mechanism radii'),
    ('payload', 'inertia', [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], 'is not symmetric'),
    ('payload', 'inertia', [[1, 0, 0], [0, -1, 0], [0, 0, 1]], 'not positive definite'),
    ('payload', 'inertia', [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.5]], 'triangle inequality'),
    ('payload', 'inertia', [[1, 0, 0], [0, 1, 0]], "'payload.inertia' must be a finite 3x3"),
])
def test_invalid_fields_are_named(rig_dict, section, key, value, fragment):
    rig_dict[section][key] = value
    refused(rig_dict, fragment)


def test_missing_sections_and_fields_are_named(rig_dict):
    refused({'legs': rig_dict['legs']}, "'payload' is missing")
    data = copy.deepcopy(rig_dict)
    del data['legs']['damping']
    refused(data, "'legs.damping' is missing")
    data = copy.deepcopy(rig_dict)
    del data['payload']['inertia']
    refused(data, "'payload.inertia' is missing")


def test_coincident_joints_are_refused(rig_dict):
    rig_dict['legs']['base_joints'][3] = rig_dict['legs']['base_joints'][2]
    refused(rig_dict, "'legs.base_joints' rows 3 and 4 coincide")


def test_zero_length_leg_is_refused(rig_dict):
    rig_dict['legs']['payload_joints'][0] = rig_dict['legs']['base_joints'][0]
    refused(rig_dict, 'leg 1 has zero length')


def test_singular_geometry_is_refused(rig_dict):
    # All six legs vertical: nothing resists a horizontal shift or a twist about z.
    base = np.array(rig_dict['legs']['base_joints'])
    rig_dict['legs']['payload_joints'] = (base + [0, 0, 0.05]).tolist()
    message = refused(rig_dict, 'the leg Jacobian is singular or badly conditioned')
    assert 'check legs.base_joints and legs.payload_joints' in message


def test_badly_conditioned_geometry_is_refused(rig_dict):
    # Legs nearly vertical: the platform is almost free to shift sideways.
    base = np.array(rig_dict['legs']['base_joints'])
    top = base.copy()
    top[:, 2] = 0.05
    top[:, :2] += 1e-6 * np.roll(base[:, :2], 1, axis=0)
    rig_dict['legs']['payload_joints'] = top.tolist()
    refused(rig_dict, 'badly conditioned (cond = ')


def test_file_errors_are_clear(tmp_path):
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text('- 1\n- 2\n')
    with pytest.raises(RigError, match='must be a mapping'):
        load_rig(wrong)


def test_with_payload_validates_and_changes_only_the_payload():
    rig = default_rig()
    heavier = rig.with_payload(21.375, [0.01, 0.0, 0.08], np.diag([0.4, 0.4, 0.77]))
    assert heavier.mass == 21.375 and np.all(heavier.base_joints == rig.base_joints)
    with pytest.raises(RigError, match="'payload.mass' must be positive"):
        rig.with_payload(-1.0, [0, 0, 0.078], np.eye(3))
