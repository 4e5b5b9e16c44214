"""Interface definitions and type hashes from the installed ``share/`` directories."""

import json
import os
from pathlib import Path
import re
from typing import Dict, List, Optional, Tuple

from macn_nav.bags.format import BagError, SCHEMA_ENCODING

_DEFINITION_SEPARATOR = '=' * 80
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))


def normalize_type(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``; anything else is a BagError."""
    parts = type_name.strip().split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    if len(parts) == 3 and all(parts) and parts[1] in ('msg', 'srv', 'action'):
        return type_name.strip()
    raise BagError(f'{type_name!r} is not a ROS interface type name (pkg/msg/Type)')


def _share_dirs() -> List[Path]:
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '')
    return [Path(prefix) / 'share' for prefix in prefixes.split(os.pathsep) if prefix]


_SERVICE_EVENT = re.compile(r'([^/]+)/srv/([A-Za-z0-9]+)_Event')


def _interface_file(type_name: str, suffix: str) -> Optional[Path]:
    """
    Find an installed interface file: ``pkg/msg/T`` -> ``share/pkg/msg/T<suffix>``.

    A service event ``pkg/srv/S_Event`` is described by its service: ``share/pkg/srv/S<suffix>``.
    """
    package, kind, name = normalize_type(type_name).split('/')
    event = _SERVICE_EVENT.fullmatch(normalize_type(type_name))
    if event is not None:
        name = event.group(2)
        suffix = '.srv' if suffix == '.msg' else suffix
    for share in _share_dirs():
        candidate = share / package / kind / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    return None


def _field_types(package: str, text: str) -> List[str]:
    """Full names (``pkg/msg/Type``) of the non-primitive field types a ``.msg`` text uses."""
    found = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or line.startswith('---'):
            continue
        base = re.split(r'[\[<]', line.split()[0], maxsplit=1)[0]
        if base in _PRIMITIVE_TYPES:
            continue
        if '/' in base:
            found.append(normalize_type(base))
        elif base == 'Header':
            found.append('std_msgs/msg/Header')
        else:
            found.append(f'{package}/msg/{base}')
    return found


def message_definition(type_name: str) -> str:
    """
    Return the ``ros2msg`` schema text of an installed message type, dependencies included.

    Dependencies follow rosbag2's order (depth first, each level sorted, each type once), under
    ``MSG: pkg/Type`` headers. A service event ``pkg/srv/S_Event`` gets the ``.srv`` text, as
    rosbag2 writes it. Raises BagError when the type or a dependency is not installed.
    """
    root = normalize_type(type_name)
    sections = []
    seen = {root}

    def read(name):
        path = _interface_file(name, '.msg')
        if path is None:
            searched = os.pathsep.join(map(str, _share_dirs())) or 'AMENT_PREFIX_PATH unset'
            raise BagError(f'{name} is not installed: no definition file under {searched}')
        return path.read_text()

    def visit(name, text):
        for dependency in sorted(set(_field_types(name.split('/')[0], text))):
            if dependency in seen:
                continue
            seen.add(dependency)
            dependency_text = read(dependency)
            package, _, short = dependency.split('/')
            sections.append(f'{_DEFINITION_SEPARATOR}\nMSG: {package}/{short}\n{dependency_text}')
            visit(dependency, dependency_text)

    root_text = read(root)
    visit(root, root_text)
    return '\n'.join([root_text] + sections)


def type_description_hash(type_name: str) -> str:
    """RIHS01 hash of an installed type, from the description rosidl generated ('' if none)."""
    path = _interface_file(type_name, '.json')
    if path is None:
        return ''
    wanted = normalize_type(type_name)
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == wanted:
            return entry.get('hash_string', '')
    return ''


def service_event_definition(type_name: str, text: str) -> Optional[Tuple[str, str]]:
    """
    Rebuild the Event message of a service from the ``.srv`` text rosbag2 stores for it.

    The Event is ``ServiceEventInfo info, Request[<=1] request, Response[<=1] response``. The
    parser we use rejects ``_`` in type names, so the rebuilt types are named ``XEvent``,
    ``XRequest``, ``XResponse`` (names do not change the CDR layout). Returns
    ``(schema name, text)``; None when ``type_name`` is no service event or ``text`` no ``.srv``.
    """
    match = _SERVICE_EVENT.fullmatch(type_name)
    if match is None:
        return None
    package, service = match.groups()
    own, _, nested = text.partition(f'\n{_DEFINITION_SEPARATOR}\n')
    request, separator, response = ('\n' + own).partition('\n---\n')
    if not separator:
        return None
    try:
        info = message_definition('service_msgs/msg/ServiceEventInfo')
    except BagError:
        return None
    parts = [
        f'service_msgs/ServiceEventInfo info\n{service}Request[<=1] request\n'
        f'{service}Response[<=1] response\n',
        f'MSG: {package}/{service}Request\n{request}\n',
        f'MSG: {package}/{service}Response\n{response}\n',
        f'MSG: service_msgs/ServiceEventInfo\n{info}',
    ] + ([nested] if nested else [])
    return f'{package}/msg/{service}Event', f'\n{_DEFINITION_SEPARATOR}\n'.join(parts)


def definition_for(type_name: str,
                   stored: Dict[str, Tuple[str, str]]) -> Optional[Tuple[str, str]]:
    """Return (encoding, text) for a type: what the bag stored, else the installed one."""
    service = re.sub(r'_Event$', '', type_name) if '/srv/' in type_name else type_name
    for candidate in (type_name, service):
        if stored.get(candidate, ('', ''))[0]:
            return stored[candidate]
    try:
        return SCHEMA_ENCODING, message_definition(type_name)
    except BagError:
        return None
