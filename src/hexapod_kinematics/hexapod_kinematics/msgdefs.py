"""Message definitions for MCAP schemas: the full ``ros2msg`` text and the RIHS01 type hash.

``ros2msg`` schema data is what rosbag2 writes (``rosbag2_cpp`` LocalMessageDefinitionSource,
``get_full_text``): the root ``.msg`` file verbatim, then for every dependency not seen yet, in
depth-first order with the dependencies of each file taken in sorted order, ``"\\n"``, a line of
80 ``=``, a line ``MSG: <pkg>/<Type>`` (the name as the field type spells it, a bare ``Type``
qualified with the package of the file that uses it) and that file verbatim. Comments and
constants stay in, exactly as in the ``.msg`` files, which the ROS wheels install under
``<sys.prefix>/share/<pkg>/msg/``.

:func:`starts_with_stamp` tells from a definition whether a serialised message starts with its
stamp (a leading ``std_msgs/Header`` or ``builtin_interfaces/Time``), which the recorder and the
live view then read from the CDR bytes without decoding (``ros.cdr.read_stamp``).

The type hash is the ``RIHS01_...`` string (REP-2016) that rosidl generated next to each
``.msg`` file (``<Type>.json``, ``type_hashes[0]``); it is what the DDS graph reports as an
endpoint's ``topic_type_hash`` and what rosbag2 stores as channel metadata ``topic_type_hash``.
:func:`recompute_type_hash` recomputes it from the same JSON (rosidl's own algorithm) for checks.

No ROS import: this module only reads files.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
import re
import sys
from pathlib import Path

SEPARATOR = '=' * 80

# rosbag2_cpp local_message_definition_source.cpp: field types ("foo_msgs/Bar" in
# "foo_msgs/Bar[] bar") at the start of a line; std::regex ECMAScript '^' = start of text only.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
# rosbag2's primitive set (no wstring there either: it is not used in common_interfaces).
_PRIMITIVES = frozenset(
    (
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
    )
)
_STAMP_FIELD_TYPES = ('std_msgs/Header', 'std_msgs/msg/Header', 'Header')
_TIME_FIELD_TYPES = ('builtin_interfaces/Time', 'builtin_interfaces/msg/Time')
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')


class MessageDefinitionError(ValueError):
    """A message type has no readable definition; the text names the type and the path tried."""


def share_dirs() -> tuple[Path, ...]:
    """Directories searched for ``<pkg>/msg/<Type>.msg``: ``$AMENT_PREFIX_PATH``'s shares, then
    ``<sys.prefix>/share`` (where the ROS wheels install them)."""
    dirs = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)]
    dirs.append(Path(sys.prefix) / 'share')
    seen: list[Path] = []
    for d in dirs:
        if str(d) != 'share' and d not in seen:
            seen.append(d)
    return tuple(seen)


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'geometry_msgs/msg/PoseStamped'`` or ``'geometry_msgs/PoseStamped'`` ->
    ``('geometry_msgs', 'msg', 'PoseStamped')``. Raises MessageDefinitionError otherwise."""
    m = _TYPE_NAME.match(type_name)
    if m is None:
        raise MessageDefinitionError(
            f'message type name {type_name!r} is not <package>/[msg/]<Type>'
        )
    return m.group(1), m.group(2) or 'msg', m.group(3)


def _find(type_name: str, suffix: str) -> Path:
    pkg, ns, name = split_type_name(type_name)
    tried = []
    for share in share_dirs():
        path = share / pkg / ns / f'{name}{suffix}'
        if path.is_file():
            return path
        tried.append(str(path))
    raise MessageDefinitionError(
        f'no {suffix} file for message type {type_name!r} (tried {", ".join(tried)})'
    )


@functools.cache
def _msg_text(type_name: str) -> str:
    return _find(type_name, '.msg').read_text(encoding='utf-8')


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)  # std::set<std::string> order


@functools.cache
def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``type_name``, byte for byte as rosbag2 writes it.

    ``type_name``: ``'geometry_msgs/msg/PoseStamped'`` (or ``'geometry_msgs/PoseStamped'``).
    Cached per type. Raises MessageDefinitionError when a ``.msg`` file is missing.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:  # rosbag2's recursion guard
            raise MessageDefinitionError(f'definition of {type_name!r} nests too deep')
        pkg = split_type_name(name)[0]
        text = _msg_text(name)
        out = text
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
        return out

    return append(type_name, 50)


def starts_with_stamp(definition: str) -> bool:
    """True if the first field of a ros2msg definition is a ``std_msgs/Header`` (whose first
    field is the stamp) or a ``builtin_interfaces/Time``: then the serialised message starts with
    the stamp and ``hexapod_kinematics.ros.cdr.read_stamp`` reads it without decoding."""
    for line in definition.split('\n'):
        if line.startswith('=' * 10):
            return False
        words = line.split('#', 1)[0].split()
        if len(words) < 2 or '=' in line.split('#', 1)[0]:  # blank, comment, constant
            continue
        return words[0] in _STAMP_FIELD_TYPES or words[0] in _TIME_FIELD_TYPES
    return False


@functools.cache
def _type_description(type_name: str) -> dict:
    return json.loads(_find(type_name, '.json').read_text(encoding='utf-8'))


def normalize_type_name(type_name: str) -> str:
    """``'geometry_msgs/PoseStamped'`` -> ``'geometry_msgs/msg/PoseStamped'``."""
    pkg, ns, name = split_type_name(type_name)
    return f'{pkg}/{ns}/{name}'


def type_hash(type_name: str) -> str:
    """The RIHS01 type hash rosidl generated for ``type_name`` (``'RIHS01_<64 hex>'``).

    Raises MessageDefinitionError when the type's ``.json`` description is not installed.
    """
    full = normalize_type_name(type_name)
    for entry in _type_description(full)['type_hashes']:
        if entry['type_name'] == full:
            return entry['hash_string']
    raise MessageDefinitionError(f'{full}.json lists no type hash for {full!r}')


def recompute_type_hash(type_name: str) -> str:
    """RIHS01 hash recomputed from the installed type description (REP-2016; the algorithm of
    rosidl_generator_type_description.calculate_type_hash): sha256 of the compact JSON of the
    description with every field's ``default_value`` removed."""
    desc = copy.deepcopy(_type_description(normalize_type_name(type_name))['type_description_msg'])
    for td in [desc['type_description'], *desc['referenced_type_descriptions']]:
        for field in td['fields']:
            del field['default_value']
    text = json.dumps(desc, ensure_ascii=True, allow_nan=False, separators=(', ', ': '))
    return 'RIHS01_' + hashlib.sha256(text.encode('utf-8')).hexdigest()
