"""rosbag2-compatible bags without rosbag2: MCAP writing, reading and repair (no rclpy here).

A bag is a directory holding ``metadata.yaml`` and ``<name>_0.mcap``, laid out as rosbag2 Jazzy
(``rosbag2_storage_mcap``) writes them, so that ``ros2 bag info/play``, the ``rosbags`` package,
Foxglove and the ``mcap`` tools read it. The modules:

* :mod:`.definitions`: the ``ros2msg`` schema text and the ``RIHS01`` hash of a message type;
* :mod:`.qos`: offered QoS profiles (metadata version 9, policies by name);
* :mod:`.metadata`: ``metadata.yaml`` and the ``rosbag2`` MCAP metadata record;
* :mod:`.fileio`: writes that survive a crash or a full disk (``_os_write`` is the seam tests
  replace, here on the package);
* :mod:`.writer`: :class:`BagWriter`;
* :mod:`.reader`: :class:`BagReader`, the one reader of the stack's bags;
* :mod:`.repair`: :func:`repair`, for the bag of a recorder that was killed;
* :mod:`.kept`: what a repair kept, recorded in the metadata so that readers treat it as partial.
"""
from __future__ import annotations

from .definitions import SEPARATOR, message_definition, normalize_type, type_hash
from .errors import BagError
from . import fileio
from .kept import REPAIR_KEY, Kept
from .metadata import METADATA_FILENAME, METADATA_VERSION, MESSAGE_ENCODING, STORAGE_IDENTIFIER
from .qos import INFINITE_DURATION, qos_dict, qos_profiles_yaml
from .reader import BagMessage, BagReader, mcap_files
from .repair import MCAP_MAGIC, repair
from .writer import LIBRARY, MCAP_PROFILE, SCHEMA_ENCODING, BagWriter

__all__ = [
    'BagError',
    'BagMessage',
    'BagReader',
    'BagWriter',
    'INFINITE_DURATION',
    'Kept',
    'mcap_files',
    'message_definition',
    'normalize_type',
    'qos_dict',
    'qos_profiles_yaml',
    'repair',
    'type_hash',
    # the format's constants
    'LIBRARY', 'MCAP_MAGIC', 'MCAP_PROFILE', 'MESSAGE_ENCODING', 'METADATA_FILENAME',
    'METADATA_VERSION', 'REPAIR_KEY', 'SCHEMA_ENCODING', 'SEPARATOR', 'STORAGE_IDENTIFIER',
]

#: every byte a bag writes goes through this (fileio looks it up here: tests replace it)
_os_write = fileio._os_write

