"""Typed errors of the bag library; each message names the bag and the problem.

The command-line tools print ``str(error)`` and exit with status 2, no traceback.
"""

from __future__ import annotations

__all__ = ['BagError', 'BagNotFoundError', 'BagCorruptError', 'TopicNotFoundError',
           'SuiteTypesError', 'BagWriteError']


class BagError(Exception):
    """Any problem with a bag that a user can act on."""


class BagNotFoundError(BagError):
    """The path does not exist or is not a rosbag2 bag (no metadata.yaml, no storage file)."""


class BagCorruptError(BagError):
    """The bag exists but its metadata or storage cannot be read (truncated, corrupt)."""


class TopicNotFoundError(BagError):
    """A topic that was asked for is not in the bag."""


class SuiteTypesError(BagError):
    """The bag does not carry the suite's message types (or carries other definitions)."""


class BagWriteError(BagError):
    """A bag cannot be created or written (existing path, unknown type)."""
