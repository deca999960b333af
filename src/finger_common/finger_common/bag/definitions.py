"""Message types as rosbag2 stores them: the ``ros2msg`` schema text and the ``RIHS01`` type hash,
both found in the ``.msg`` and ``.json`` files the installed message packages carry."""
from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Iterable

from .errors import BagError

SEPARATOR = '=' * 80

_TYPENAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
# A field type at the start of a line of a .msg file: "std_msgs/Header" in "std_msgs/Header[] h".
# Same semantics as rosbag2's scanner (``^`` is the start of the text only; ``\s`` ASCII), so that
# the dependencies found, and thus the text, are the same.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
# rosbag2's list, plus wstring: rosbag2 would look for a type "<pkg>/wstring", fail, and fall back
# to an IDL definition; no message of this project uses wstring.
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
_MAX_DEPTH = 50


def _share_dirs(share_dirs: Iterable[os.PathLike | str] | None) -> list[Path]:
    if share_dirs is not None:
        return [Path(d) for d in share_dirs]
    dirs = [Path(sys.prefix) / 'share']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    unique: list[Path] = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def _split_type(type_name: str) -> tuple[str, str]:
    match = _TYPENAME.match(type_name)
    if not match:
        raise BagError(
            f'message type {type_name!r} not understood: expected "package/msg/Name"')
    return match.group(1), match.group(2)


def normalize_type(type_name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``."""
    package, name = _split_type(type_name)
    return f'{package}/msg/{name}'


def _find_interface_file(type_name: str, suffix: str, dirs: list[Path]) -> Path:
    package, name = _split_type(type_name)
    for share in dirs:
        candidate = share / package / 'msg' / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    searched = ', '.join(str(d) for d in dirs) or '(none)'
    raise BagError(
        f'message type {type_name!r}: no {package}/msg/{name}{suffix} in the share '
        f'directories searched: {searched}')


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)  # rosbag2 keeps them in a std::set: byte order


def message_definition(type_name: str,
                       share_dirs: list[Path] | None = None) -> str:
    """The ``ros2msg`` schema text rosbag2 stores for ``type_name``.

    The root ``.msg`` text verbatim; then, depth first and in sorted order at each level, every
    non-primitive field type once, each as ``\\n`` + 80 ``=`` + ``\\nMSG: <type as written in the
    .msg>\\n`` + that type's ``.msg`` text verbatim. A field type without a package is taken from
    the package of the message that uses it (``MSG: visualization_msgs/UVCoordinate``).
    """
    dirs = _share_dirs(share_dirs)
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'message type {type_name!r}: definitions nest too deeply')
        path = _find_interface_file(name, '.msg', dirs)
        try:
            text = path.read_bytes().decode('utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            raise BagError(f'message type {name!r}: cannot read {path}: {exc}') from None
        package, _ = _split_type(name)
        parts = [text]
        for dep in _msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            try:
                dep_text = text_of(dep, depth - 1)
            except BagError as exc:
                if name == type_name:
                    raise BagError(f'{exc} (needed by {type_name})') from None
                raise
            parts.append(f'\n{SEPARATOR}\nMSG: {dep}\n{dep_text}')
        return ''.join(parts)

    _split_type(type_name)
    return text_of(type_name, _MAX_DEPTH)


def type_hash(type_name: str, share_dirs: list[Path] | None = None) -> str:
    """The ``RIHS01_...`` type description hash of ``type_name`` (from the package's ``.json``)."""
    dirs = _share_dirs(share_dirs)
    path = _find_interface_file(type_name, '.json', dirs)
    full = normalize_type(type_name)
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError) as exc:
        raise BagError(f'message type {full!r}: cannot read {path}: {exc}') from None
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return str(entry['hash_string'])
    raise BagError(f'message type {full!r}: no type_hashes entry for it in {path}')
