"""The suite's rosbags typestore: standard ROS 2 Jazzy types plus iso_interfaces.

iso_interfaces' types are registered from the ``.msg`` files of the *installed* package
(found through the ament index), so a bag written here carries exactly the definitions and
type hashes (RIHS01) that the running nodes use.
"""

from __future__ import annotations

import functools
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import SuiteTypesError

__all__ = ['INTERFACES_PACKAGE', 'suite_typestore', 'suite_msg_files', 'suite_type_names']

INTERFACES_PACKAGE = 'iso_interfaces'


def suite_msg_files() -> list[Path]:
    """The installed iso_interfaces ``msg/*.msg`` files (share directory of the package).

    Raises:
        SuiteTypesError: the package is not installed (workspace not built / not sourced).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = Path(get_package_share_directory(INTERFACES_PACKAGE))
    except PackageNotFoundError:
        raise SuiteTypesError(f'package {INTERFACES_PACKAGE!r} is not installed: build the '
                              'workspace and source env.sh (AMENT_PREFIX_PATH)') from None
    files = sorted((share / 'msg').glob('*.msg'))
    if not files:
        raise SuiteTypesError(f'no .msg files in {share / "msg"}: iso_interfaces is not built')
    return files


@functools.lru_cache(maxsize=1)
def suite_typestore() -> Typestore:
    """Jazzy's standard types plus every iso_interfaces message (cached, one per process)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in suite_msg_files():
        types.update(get_types_from_msg(path.read_text(), f'{INTERFACES_PACKAGE}/msg/{path.stem}'))
    store.register(types)
    return store


def suite_type_names() -> tuple[str, ...]:
    """Names of the suite's own message types, e.g. ``iso_interfaces/msg/SensorFrame``."""
    return tuple(f'{INTERFACES_PACKAGE}/msg/{p.stem}' for p in suite_msg_files())
