#!/usr/bin/env python3
"""Make the ROS wheels' exported CMake files resolve inside this venv.

The ROS 2 Jazzy wheels were built in a manylinux container whose Python lived
under /opt/python/cp311-cp311. Their exported CMake targets (for example
std_msgs::std_msgs__rosidl_generator_py) still name that container's Python
include directory and numpy include directory in INTERFACE_INCLUDE_DIRECTORIES.
CMake refuses to generate a build that links such a target when the directory
does not exist, so `colcon build` of any package that generates Python bindings
for messages depending on them (iso_interfaces depends on std_msgs and
geometry_msgs) fails.

Run with the venv's own interpreter. This rewrites, in the CMake files under
sys.prefix only (never outside the venv):
  <container>/include/pythonX.Y                      -> this Python's include dir
  <container>/lib/pythonX.Y/site-packages/numpy/...   -> this venv's numpy
  <container>/lib/pythonX.Y/site-packages             -> this venv's site-packages
and then checks that every rewritten path exists. Idempotent: a second run finds
nothing to rewrite. Exits non-zero if a container path it cannot map remains.
"""
import os
import re
import sys
import sysconfig

CONTAINER = r'/opt/python/cp3\d+-cp3\d+[a-z]*'
PY_INCLUDE = re.compile(CONTAINER + r'/include/python3\.\d+[a-z]*')
NUMPY = re.compile(CONTAINER + r'/lib/python3\.\d+/site-packages/numpy(?=[/;"\s)]|$)')
SITE = re.compile(CONTAINER + r'/lib/python3\.\d+/site-packages(?=[/;"\s)]|$)')
ANY = re.compile(CONTAINER + r'[^;"\s)]*')


def targets():
    """Directories (inside the venv) that the container paths map to."""
    py_include = sysconfig.get_paths()['include']
    if not os.path.isfile(os.path.join(py_include, 'Python.h')):
        sys.exit(f'fix_cmake_paths: no Python.h in {py_include}: install the '
                 'Python development headers for this interpreter')
    import numpy
    numpy_dir = os.path.dirname(numpy.__file__)
    site = sysconfig.get_paths()['purelib']
    return py_include, numpy_dir, site


def cmake_files(prefix):
    for sub in ('share', 'lib'):
        top = os.path.join(prefix, sub)
        for dirpath, _dirnames, filenames in os.walk(top):
            for name in filenames:
                if name.endswith('.cmake') or name == 'CMakeLists.txt':
                    yield os.path.join(dirpath, name)


def main():
    prefix = sys.prefix
    if prefix == sys.base_prefix:
        sys.exit('fix_cmake_paths: run this with the virtual environment\'s python')
    py_include, numpy_dir, site = targets()

    changed = 0
    leftovers = []
    for path in cmake_files(prefix):
        with open(path, encoding='utf-8', errors='surrogateescape') as f:
            text = f.read()
        if '/opt/python/' not in text:
            continue
        new = PY_INCLUDE.sub(py_include, text)
        new = NUMPY.sub(numpy_dir, new)
        new = SITE.sub(site, new)
        leftovers += [(path, m.group(0)) for m in ANY.finditer(new)]
        if new != text:
            with open(path, 'w', encoding='utf-8', errors='surrogateescape') as f:
                f.write(new)
            changed += 1

    # Every include dir that a rewritten file now names must exist.
    missing = set()
    for path in cmake_files(prefix):
        with open(path, encoding='utf-8', errors='surrogateescape') as f:
            text = f.read()
        for m in re.finditer(r'INTERFACE_INCLUDE_DIRECTORIES "([^"]*)"', text):
            for inc in m.group(1).split(';'):
                if inc.startswith((py_include, numpy_dir)) and not os.path.isdir(inc):
                    missing.add((path, inc))

    print(f'fix_cmake_paths: rewrote {changed} CMake file(s) under {prefix}; '
          f'python include {py_include}, numpy {numpy_dir}')
    for path, inc in sorted(missing):
        print(f'fix_cmake_paths: {os.path.relpath(path, prefix)} names missing {inc}',
              file=sys.stderr)
    for path, rest in leftovers:
        print(f'fix_cmake_paths: {os.path.relpath(path, prefix)} still names {rest}',
              file=sys.stderr)
    return 1 if (missing or leftovers) else 0


if __name__ == '__main__':
    sys.exit(main())
