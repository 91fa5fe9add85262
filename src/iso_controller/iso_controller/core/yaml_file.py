"""Reading a YAML file with errors that name the file and the problem (rig files,
calibration files). Plain Python, no ROS."""

from __future__ import annotations

from pathlib import Path

import yaml

__all__ = ['load_yaml_file']


def load_yaml_file(path, error_type: type, cannot_read: str, not_yaml: str):
    """The parsed contents of the YAML file at `path`.

    Raises error_type(cannot_read or not_yaml, formatted with {path} and {reason}) when the
    file cannot be read or is not YAML, without the traceback of the cause.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise error_type(cannot_read.format(path=path, reason=err.strerror)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise error_type(not_yaml.format(path=path, reason=err)) from None
