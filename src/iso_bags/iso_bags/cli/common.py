"""What the bag tools share: error reporting without tracebacks, settings and rig options."""

from __future__ import annotations

import sys

import yaml

from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import RigError, default_rig, load_rig
from iso_controller.core.settings import ControllerSettings, SettingsError

from ..errors import BagError

__all__ = ['USER_ERRORS', 'run', 'add_settings_options', 'settings_from_args', 'model_from_args',
           'parse_set']

#: Errors that are the user's to fix: printed as one line, exit status 2.
USER_ERRORS = (BagError, SettingsError, RigError)


def run(prog: str, main, argv=None) -> int:
    """Run main(argv); a user error is printed as 'prog: error: message', exit 2."""
    try:
        return int(main(argv) or 0)
    except USER_ERRORS as error:
        print(f'{prog}: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def add_settings_options(parser) -> None:
    parser.add_argument('--params', metavar='YAML',
                        help='controller parameter file (ros__parameters layout)')
    parser.add_argument('--node', default=None,
                        help='node whose ros__parameters to take when --params has several')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='KEY=VALUE', help='override one controller setting (repeatable)')
    parser.add_argument('--rig', default=None, help='rig YAML (default: the default rig)')


def parse_set(text: str, defaults: ControllerSettings):
    """'key=value' -> (key, value typed like the setting's default)."""
    if '=' not in text:
        raise SettingsError(f'--set {text!r}: expected KEY=VALUE')
    key, raw = (part.strip() for part in text.split('=', 1))
    if key not in ControllerSettings.field_names():
        raise SettingsError(f'--set {key}: unknown controller setting; known: '
                            f'{list(ControllerSettings.field_names())}')
    kind = type(getattr(defaults, key))
    try:
        if kind is bool:
            lowered = raw.lower()
            if lowered not in ('true', 'false', '1', '0'):
                raise ValueError
            return key, lowered in ('true', '1')
        return key, kind(raw)
    except ValueError:
        raise SettingsError(f'--set {key}={raw}: not a {kind.__name__}') from None


def _ros_parameters(path: str, node: str | None) -> dict:
    try:
        with open(path) as stream:
            data = yaml.safe_load(stream)
    except OSError as error:
        raise SettingsError(f'cannot read parameter file {path}: {error.strerror}') from None
    except yaml.YAMLError as error:
        raise SettingsError(f'parameter file {path} is not valid YAML: {error}') from None
    if not isinstance(data, dict):
        raise SettingsError(f'parameter file {path}: expected a mapping of node names')
    found = {name: entry['ros__parameters'] for name, entry in data.items()
             if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict)}
    if not found:
        raise SettingsError(f'parameter file {path}: no <node>: ros__parameters: section')
    if node is not None:
        key = next((k for k in found if k.strip('/') == node.strip('/')), None)
        if key is None:
            raise SettingsError(f'parameter file {path}: no node {node!r}; it has {list(found)}')
        return found[key]
    if len(found) > 1:
        raise SettingsError(f'parameter file {path} has several nodes {list(found)}: '
                            'choose one with --node')
    return next(iter(found.values()))


def settings_from_args(args, sample_rate_hz: float | None = None):
    """ControllerSettings from --params and --set; returns (settings, explicit keys).

    Parameters the file has that are not controller settings (the node's own, such as
    topic options) are reported on stderr and otherwise ignored. If the sample rate is
    not given explicitly and sample_rate_hz is, that is used.
    """
    values = {}
    if args.params:
        params = _ros_parameters(args.params, args.node)
        known = set(ControllerSettings.field_names())
        ignored = sorted(set(params) - known)
        if ignored:
            print(f'note: ignoring parameters that are not controller settings: {ignored}',
                  file=sys.stderr)
        values.update({k: v for k, v in params.items() if k in known})
    defaults = ControllerSettings()
    for text in args.overrides:
        key, value = parse_set(text, defaults)
        values[key] = value
    if 'sample_rate_hz' not in values and sample_rate_hz is not None:
        values['sample_rate_hz'] = float(sample_rate_hz)
    try:
        settings = ControllerSettings.from_dict(values)
    except TypeError as error:
        raise SettingsError(str(error)) from None
    settings.check()
    return settings, set(values)


def model_from_args(args):
    """Mechanism model of --rig (or the default rig)."""
    rig = load_rig(args.rig) if args.rig else default_rig()
    return mechanism_model(rig)
