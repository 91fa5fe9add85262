"""config/foxglove_layout.json shows only what the suite publishes: every panel of its tree is
configured, and every message path names a topic of the topic contract and fields (with
valid indices) of that topic's message type."""
from __future__ import annotations

import importlib
import json
import re

import pytest

from conftest import REPO_ROOT

from iso_controller import topics

LAYOUT = REPO_ROOT / 'config' / 'foxglove_layout.json'
TYPES = {'/' + name.lstrip('/'): kind for name, kind in
         {**topics.MESSAGE_TYPES, **topics.TOOL_MESSAGE_TYPES}.items()}
SEGMENT = re.compile(r'^(\w+)(?:\[(\d+|:)\])?$')


def message_class(kind: str):
    package, _, name = kind.replace('/msg/', '/').partition('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def resolve(kind: str, fields: str) -> str:
    """The type string of `fields` (a.b[2].c) inside message type `kind`; AssertionError
    naming the first segment that does not exist or is indexed wrongly."""
    current = kind
    for segment in fields.split('.') if fields else []:
        found = SEGMENT.match(segment)
        assert found, f'{segment!r} is not a field name with an optional [index] or [:]'
        name, index = found.groups()
        declared = message_class(current).get_fields_and_field_types()
        assert name in declared, f'{current} has no field {name!r} ({sorted(declared)})'
        current = declared[name]
        if index is None:
            continue
        array = re.match(r'^sequence<(.+)>$|^(.+)\[(\d+)\]$', current)
        assert array, f'{name} of type {current} is not an array, cannot take [{index}]'
        element = array.group(1) or array.group(2)
        if array.group(3) and index != ':':
            assert int(index) < int(array.group(3)), f'{name}[{index}] is past {current}'
        current = element
    return current


def message_paths(config: dict):
    for panel in config.values():
        for item in panel.get('paths', []):
            yield item['value']
        for key in ('xAxisPath',):
            if key in panel:
                yield panel[key]['value']
        for key in ('topicPath', 'topicToRender'):
            if key in panel:
                yield panel[key]


def panel_ids(node):
    if isinstance(node, str):
        yield node
        return
    yield from panel_ids(node['first'])
    yield from panel_ids(node['second'])


def test_every_panel_of_the_layout_is_configured_and_every_configuration_shown():
    layout = json.loads(LAYOUT.read_text())
    shown = list(panel_ids(layout['layout']))
    assert sorted(shown) == sorted(layout['configById'])
    assert len(set(shown)) == len(shown)


@pytest.mark.parametrize('path', sorted(set(message_paths(
    json.loads(LAYOUT.read_text())['configById']))))
def test_every_message_path_names_a_published_topic_and_its_fields(path):
    topic = next((t for t in sorted(TYPES, key=len, reverse=True)
                  if path == t or path.startswith(t + '.')), None)
    assert topic is not None, f'{path}: no topic of the suite ({sorted(TYPES)})'
    kind = resolve(TYPES[topic], path[len(topic) + 1:])
    if path != topic and not path.endswith('.note'):
        assert kind in ('double', 'float', 'uint64', 'int64', 'uint32', 'boolean') \
            or kind.startswith('sequence<double>'), f'{path} is {kind}: not plottable'


def test_the_resolver_refuses_what_does_not_exist():
    with pytest.raises(AssertionError, match='no field'):
        resolve('iso_interfaces/msg/MonitorReport', 'etta[0]')
    with pytest.raises(AssertionError, match='past'):
        resolve('iso_interfaces/msg/MonitorReport', 'eta[6]')
    with pytest.raises(AssertionError, match='not an array'):
        resolve('geometry_msgs/msg/WrenchStamped', 'wrench[0]')
