"""Every package's package.xml declares what its Python code imports.

rosdep installs a package's dependencies from package.xml alone, and colcon orders the
build by it: an import that is not declared works here (the venv has everything) and breaks
on a machine set up with `rosdep install`. The check reads the imports from the sources
(ast, so nothing is imported), maps each to its rosdep key and looks for it among the
depend / exec_depend entries.
"""
import ast
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import REPO_ROOT

SRC = REPO_ROOT / 'src'

# Import name -> rosdep key, for every module the packages import from outside the standard
# library and the workspace; a ROS package's key is its own name. None: deliberately not
# declared, with why.
ROSDEP_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'ruamel': 'python3-ruamel.yaml',
    'matplotlib': 'python3-matplotlib',
    # rosdep has no distribution package for it, only the pip key
    'rosbags': 'python3-rosbags-pip',
    # NI's driver installer provides it; imported only when the nidaqmx backend opens, so
    # the bridge runs without it (docs/daq_bridge.md); rosdep has no key for it
    'nidaqmx': None,
    **{name: name for name in (
        'rclpy', 'ament_index_python', 'launch', 'launch_ros', 'builtin_interfaces',
        'diagnostic_msgs', 'geometry_msgs', 'rcl_interfaces', 'rosgraph_msgs', 'sensor_msgs',
        'std_msgs', 'std_srvs')},
}

# Declarations missing from package.xml files this change could not edit (their owners
# change them at the same time). The test insists they are still missing, so the entry
# has to go once the package.xml is fixed.
PENDING: dict = {}


def python_packages():
    return sorted(p.parent.name for p in SRC.glob('*/package.xml')
                  if (p.parent / p.parent.name / '__init__.py').is_file())


def imported_modules(package_dir):
    """Top-level names of every absolute import in the package's sources (setup.py aside:
    setuptools is the build's, not the package's)."""
    found = {}
    for path in sorted(package_dir.rglob('*.py')):
        if path.name == 'setup.py' or 'build' in path.relative_to(package_dir).parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split('.')[0], path.relative_to(package_dir))
    return found


def declared(package_dir):
    root = ET.parse(package_dir / 'package.xml').getroot()
    return {e.text.strip() for tag in ('depend', 'exec_depend') for e in root.iter(tag)
            if e.text}


def workspace_packages():
    return {p.parent.name for p in SRC.glob('*/package.xml')}


def test_the_table_knows_every_import():
    # a new dependency gets its rosdep key here: a guess from the module name would be
    # wrong for most Python libraries (yaml is python3-yaml)
    unknown = {}
    for package in python_packages():
        for module, where in imported_modules(SRC / package).items():
            if (module not in sys.stdlib_module_names and module not in workspace_packages()
                    and module not in ROSDEP_KEYS):
                unknown[module] = f'{package}/{where}'
    assert not unknown, f'imports without a rosdep key in ROSDEP_KEYS: {unknown}'


@pytest.mark.parametrize('package', python_packages())
def test_package_xml_declares_every_import(package):
    package_dir = SRC / package
    needed = {}
    for module, where in imported_modules(package_dir).items():
        if module in sys.stdlib_module_names or module == package:
            continue
        # a workspace package is declared by its name (iso_interfaces, iso_controller)
        key = module if module in workspace_packages() else ROSDEP_KEYS.get(module, module)
        if key is not None:
            needed.setdefault(key, f'{module} ({where})')
    missing = {key: needed[key] for key in needed if key not in declared(package_dir)}
    pending = PENDING.get(package, set())
    assert set(missing) == pending, (
        f'{package}/package.xml: add <exec_depend> for {dict(sorted(missing.items()))}'
        if set(missing) - pending else
        f'{package}/package.xml now declares {sorted(pending - set(missing))}: '
        'remove them from PENDING')
