"""The installed iso_model and iso_demo_offline executables, run as a user runs them."""

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest


def run(*args, check=True):
    exe = shutil.which(args[0])
    assert exe, f'{args[0]} is not on PATH: build the workspace and source env.sh'
    return subprocess.run([exe, *args[1:]], capture_output=True, text=True, timeout=120,
                          check=check)


def test_iso_model_json_has_the_documented_keys_and_values():
    out = json.loads(run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '1',
                         '--json').stdout)
    np.testing.assert_allclose(out['natural_frequencies_hz'],
                               [42.08, 42.08, 82.03, 83.28, 114.65, 114.65], atol=0.01)
    assert out['natural_frequencies_hz'] == sorted(out['natural_frequencies_hz'])
    omega = 2 * math.pi * np.array(out['natural_frequencies_hz'])
    np.testing.assert_allclose(out['gains']['g_II'], omega ** 2, rtol=1e-9)     # eq. 26
    np.testing.assert_allclose(out['gains']['g_P'], omega ** 2 / (0.5 * (2 * math.pi * 5) ** 2)
                               - 1, rtol=1e-9)
    psi = np.array(out['psi'])
    assert psi.shape == (6, 6)
    assert out['psi_condition_number'] == pytest.approx(omega.max() / omega.min(), rel=1e-6)
    assert out['c_over_k'] == pytest.approx(100.0 / 3.033e6)
    np.testing.assert_allclose(out['damping_decentralized'],
                               [0.572, 0.572, 0.300, 0.295, 0.220, 0.220], atol=0.002)


def test_iso_model_says_what_the_stability_gate_says():
    """The verdict the controller node would give (core/stability.py), in the table and the
    JSON: the paper's design passes, zeta 0.001 is refused with its growing pole."""
    table = run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '0.001').stdout
    assert 'isotropic: REFUSED' in table and 'grows at' in table, table
    assert 'decentralized: passes' in table
    good = json.loads(run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '1',
                          '--json').stdout)['stability']
    assert good['isotropic']['passes'] and good['decentralized']['passes']
    assert good['isotropic']['radius'] < math.exp(-0.2 / 10000.0)
    bad = json.loads(run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '0.001',
                         '--json').stdout)['stability']
    assert not bad['isotropic']['passes'] and bad['isotropic']['radius'] > 1.0
    assert bad['isotropic']['decay_rate_per_s'] < 0


def test_iso_model_table_and_errors(tmp_path):
    table = run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '1').stdout
    assert 'g_II' in table and '114.648' in table
    bad = run('iso_model', '--eta', '0.5', '--corner-hz', '100', '--zeta', '1', check=False)
    assert bad.returncode == 2 and 'negative proportional gain' in bad.stderr
    assert 'Traceback' not in bad.stderr
    rig = tmp_path / 'rig.yaml'
    rig.write_text('legs: {}\npayload: {}\n')
    bad = run('iso_model', '--rig', str(rig), '--eta', '0.5', '--corner-hz', '5', '--zeta', '1',
              check=False)
    assert bad.returncode == 2 and "'legs.base_joints' is missing" in bad.stderr


def test_offline_demo_writes_its_figure_and_numbers(tmp_path):
    result = run('iso_demo_offline', '--out', str(tmp_path))
    assert 'isotropic, 10 kHz, delay compensation' in result.stdout
    summary = json.loads((tmp_path / 'demo_offline.json').read_text())
    compensated = next(c for c in summary['cases'] if c['label'].startswith('isotropic, 10 kHz, d'))
    corners = [m['corner_hz'] for m in compensated['modes']]
    assert max(corners) - min(corners) < 0.05 * 5.0          # isotropic within 5 %
    png = (tmp_path / 'transmissibility_offline.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 20_000


ASYMMETRIC_RIG = str(Path(__file__).parent / 'data' / 'asymmetric_rig.yaml')


def offline_design(*args):
    return json.loads(run('iso_demo_offline', '--design', 'discrete', *args, '--json').stdout)


def test_offline_discrete_design_json_is_the_documented_object():
    out = offline_design('--sample-rate-hz', '2000', '--loop-delay-samples', '1')
    assert out['refused'] is None and 'best_corner_hz' not in out
    assert len(out['modes']) == 6
    for mode in out['modes']:
        assert set(mode) == {'natural_frequency_hz', 'eta', 'corner_hz', 'zeta',
                             't_rel_error_10hz'}
        assert mode['t_rel_error_10hz'] < 0.05
        assert mode['corner_hz'] == pytest.approx(5.0, rel=0.05)
    assert set(out['spread']) == {'eta', 'corner_hz', 'zeta'}
    assert max(out['spread'].values()) <= 0.05
    np.testing.assert_allclose([m['natural_frequency_hz'] for m in out['modes']],
                               [42.08, 42.08, 82.03, 83.28, 114.65, 114.65], atol=0.01)


def test_offline_discrete_design_refusal_names_the_reason_and_the_corner():
    # 1 kHz with one extra sample from the leg forces alone: refused, and no corner passes
    # on the default rig; with the base acceleration (the default) the paper's design
    # passes, within 5 % of the continuous loop at 10 Hz in every mode, and isotropic.
    out = offline_design('--sample-rate-hz', '1000', '--loop-delay-samples', '1',
                         '--no-base-accel')
    assert 'refused' in out['refused'] and 'best_corner_hz' in out
    assert out['best_corner_hz'] is None
    out = offline_design('--sample-rate-hz', '1000', '--loop-delay-samples', '1')
    assert out['refused'] is None
    assert max(m['t_rel_error_10hz'] for m in out['modes']) < 0.05
    assert max(out['spread'].values()) <= 0.05
    # 1 kHz without: the paper's design passes.
    assert offline_design('--sample-rate-hz', '1000', '--loop-delay-samples', '0')['refused'] \
        is None
    # A corner near the 1 Hz high-pass is refused at 2 kHz, and the lowest that passes
    # (3.84 Hz on iso_model --limits' grid) is named and passes.
    low = offline_design('--sample-rate-hz', '2000', '--loop-delay-samples', '1',
                         '--corner-hz', '2.5')
    assert low['refused'] and low['best_corner_hz'] > 2.5
    again = offline_design('--sample-rate-hz', '2000', '--loop-delay-samples', '1',
                           '--corner-hz', str(low['best_corner_hz']))
    assert again['refused'] is None
    # Another rig: the asymmetric test rig's modes (39.5 to 134.8 Hz) from --rig.
    other = offline_design('--sample-rate-hz', '10000', '--loop-delay-samples', '1',
                           '--rig', ASYMMETRIC_RIG)
    assert other['modes'][0]['natural_frequency_hz'] == pytest.approx(39.54, abs=0.01)
    assert other['refused'] is None
    assert max(m['t_rel_error_10hz'] for m in other['modes']) < 0.02
    bad = run('iso_demo_offline', '--design', 'discrete', '--loop-delay-samples', '-1',
              '--json', check=False)
    assert bad.returncode == 2 and '--loop-delay-samples' in bad.stderr


def test_iso_model_discrete_design_and_its_refusal():
    out = json.loads(run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '1',
                         '--design', 'discrete', '--sample-rate-hz', '2000',
                         '--loop-delay-samples', '1', '--json').stdout)
    section = out['discrete_design']
    assert section['refused'] is None and section['band_error'] < 0.05
    assert section['spectral_radius'] < 1.0
    np.testing.assert_allclose(section['identified']['corner_hz'], 5.0, rtol=0.05)
    table = run('iso_model', '--eta', '0.5', '--corner-hz', '5', '--zeta', '1', '--design',
                'discrete', '--sample-rate-hz', '1000', '--loop-delay-samples', '1',
                '--no-base-accel').stdout
    assert 'REFUSED' in table and 'lowest corner that passes: none' in table


def test_iso_model_limits_report_and_plot(tmp_path):
    plot = tmp_path / 'limits.png'
    out = json.loads(run('iso_model', '--limits', '--sample-rate-hz', '2000',
                         '--loop-delay-samples', '1', '--plot', str(plot), '--json').stdout)
    assert plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    points = out['table']
    assert {(p['eta'], p['zeta']) for p in points} == {(e, z) for e in (0.3, 0.5, 0.7)
                                                      for z in (0.7, 1.0)}
    for p in points:
        # Passing means within 5 % up to 10 Hz and isotropic; failing says why.
        if p['passed']:
            assert p['band_error'] <= 0.05 and p['spread'] <= 0.05 and p['reason'] is None
        else:
            assert p['reason']
    paper = [p for p in points if p['eta'] == 0.5 and p['zeta'] == 1.0 and p['passed']]
    assert paper and min(p['corner_hz'] for p in paper) < 5.0     # 5 Hz passes at 2 kHz
    # The plot's grid over rate: a faster loop never needs a higher corner.
    lowest = {rate: math.inf if corner is None else corner
              for rate, corner in out['plot']['lowest_passing_corner_hz'].items()}
    assert lowest['500'] >= lowest['1000'] >= lowest['2000'] >= lowest['10000']
    assert lowest['2000'] < 5.0
    text = run('iso_model', '--limits', '--sample-rate-hz', '2000', '--loop-delay-samples',
               '1', '--plot', str(plot)).stdout
    assert 'lowest passing corner for eta 0.5, zeta 1' in text and '+' in text
    bad = run('iso_model', '--limits', '--corner-hz', '5', check=False)
    assert bad.returncode == 2 and '--corner-hz' in bad.stderr
