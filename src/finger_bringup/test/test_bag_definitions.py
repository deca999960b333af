"""finger_common.bag's message definitions, type hashes and QoS text, as rosbag2 Jazzy writes them."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from bag_helpers import TS, TYPES
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from finger_common import bag
from finger_common.bag import BagError

SEP = '\n' + '=' * 80 + '\n'


def _share() -> Path:
    import sys
    return Path(sys.prefix) / 'share'


def _msg_file(type_as_written: str) -> str:
    pkg, name = type_as_written.split('/')[0], type_as_written.split('/')[-1]
    return (_share() / pkg / 'msg' / f'{name}.msg').read_text()


def test_joint_state_definition_structure():
    text = bag.message_definition('sensor_msgs/msg/JointState')
    parts = text.split(SEP)
    assert parts[0] == _msg_file('sensor_msgs/JointState')
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert parts[1] == 'MSG: std_msgs/Header\n' + _msg_file('std_msgs/Header')
    assert parts[2] == 'MSG: builtin_interfaces/Time\n' + _msg_file('builtin_interfaces/Time')
    # The short form of the type name gives the same text.
    assert bag.message_definition('sensor_msgs/JointState') == text


def test_marker_definition_resolves_package_relative_types_once():
    text = bag.message_definition('visualization_msgs/msg/Marker')
    names = [p.split('\n', 1)[0] for p in text.split(SEP)[1:]]
    assert len(names) == len(set(names))
    # Marker.msg says "UVCoordinate[]" and "MeshFile": resolved in the same package.
    assert 'MSG: visualization_msgs/UVCoordinate' in names
    assert 'MSG: visualization_msgs/MeshFile' in names
    assert 'MSG: std_msgs/Header' in names and 'MSG: builtin_interfaces/Duration' in names
    # Depth first, sorted at each level: Header's own dependency follows it directly.
    i = names.index('MSG: std_msgs/Header')
    assert names[:i + 1] == sorted(names[:i + 1])
    assert 'MSG: builtin_interfaces/Time' in names
    # constants and comments are kept verbatim
    assert text.startswith(_msg_file('visualization_msgs/Marker'))
    assert 'int32 ARROW=0' in text


# rosbag2 Jazzy (libmcap 1.1.0) wrote this schema for rcl_interfaces/msg/ParameterEvent in
# ros2/rosbag2 rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap, structure kept verbatim; the
# builtin_interfaces/Time.msg of that time had a shorter comment, so its block is swapped for the
# installed file below.
_PARAMETER_EVENT_LAYOUT = [
    ('rcl_interfaces/ParameterEvent', None),
    ('builtin_interfaces/Time', 'MSG: builtin_interfaces/Time'),
    ('rcl_interfaces/Parameter', 'MSG: rcl_interfaces/Parameter'),
    ('rcl_interfaces/ParameterValue', 'MSG: rcl_interfaces/ParameterValue'),
]
_ROSBAG2_PARAMETER_HEAD = (
    '# This message contains a parameter event.\n'
    '# Because the parameter event was an atomic update, a specific parameter name\n'
    '# can only be in one of the three sets.\n\n'
    '# The time stamp when this parameter event occurred.\n'
    'builtin_interfaces/Time stamp\n\n'
    '# Fully qualified ROS path to node.\n'
    'string node\n\n'
    '# New parameters that have been set for this node.\n'
    'Parameter[] new_parameters\n\n'
    '# Parameters that have been changed during this event.\n'
    'Parameter[] changed_parameters\n\n'
    '# Parameters that have been deleted during this event.\n'
    'Parameter[] deleted_parameters\n'
    '\n================================================================================\n'
    'MSG: builtin_interfaces/Time\n')


def test_definition_matches_rosbag2_recorded_layout():
    text = bag.message_definition('rcl_interfaces/msg/ParameterEvent')
    assert text.startswith(_ROSBAG2_PARAMETER_HEAD)
    expected = ''
    for type_as_written, delimiter in _PARAMETER_EVENT_LAYOUT:
        if delimiter:
            expected += SEP + delimiter + '\n'
        expected += _msg_file(type_as_written)
    assert text == expected


@pytest.mark.parametrize('type_name', sorted(set(TYPES.values())) + [
    'rcl_interfaces/msg/ParameterEvent', 'geometry_msgs/msg/PointStamped'])
def test_definition_parses_and_hashes_like_the_typestore(type_name):
    """rosbags parses our text into exactly the Jazzy types: same fields, constants, RIHS01."""
    text = bag.message_definition(type_name)
    parsed = get_types_from_msg(text, type_name)
    fresh = get_typestore(Stores.EMPTY)
    fresh.register(parsed)
    for name in parsed:
        assert fresh.fielddefs[name] == TS.fielddefs[name], name
    assert fresh.hash_rihs01(type_name) == bag.type_hash(type_name)
    assert bag.type_hash(type_name) == TS.hash_rihs01(type_name)
    assert bag.type_hash(type_name).startswith('RIHS01_')


def test_unknown_type_names_type_and_dirs(tmp_path):
    with pytest.raises(BagError) as err:
        bag.message_definition('finger_msgs/msg/Nope', share_dirs=[tmp_path])
    assert 'finger_msgs/msg/Nope' in str(err.value) and str(tmp_path) in str(err.value)
    with pytest.raises(BagError, match='finger_msgs/msg/Nope'):
        bag.type_hash('finger_msgs/msg/Nope')
    with pytest.raises(BagError, match='not understood'):
        bag.message_definition('JointState')
    with pytest.raises(ValueError):  # BagError is a ValueError
        bag.message_definition('sensor_msgs/msg/NoSuchThing')
    # a missing dependency is named together with the root type
    pkg = tmp_path / 'my_msgs' / 'msg'
    pkg.mkdir(parents=True)
    (pkg / 'A.msg').write_text('other_msgs/B b\n')
    with pytest.raises(BagError, match=r'other_msgs/B.*needed by my_msgs/msg/A'):
        bag.message_definition('my_msgs/msg/A', share_dirs=[tmp_path])


def test_definition_scanner_quirks(tmp_path):
    """Arrays, bounded types, constants, defaults and comments, as rosbag2's scanner sees them."""
    pkg = tmp_path / 'my_msgs' / 'msg'
    pkg.mkdir(parents=True)
    (pkg / 'A.msg').write_text(
        '# B in a comment is no field\n'
        'uint8 K=1\n'
        'string<=8 bounded\n'
        'string<=4[<=3] bounded_array\n'
        'B[<=2] b_bounded\n'
        '  B[4] b_fixed\n'
        'C c 0\n'
        'int32[] values [1, 2]\n')
    (pkg / 'B.msg').write_text('C c\n')
    (pkg / 'C.msg').write_text('float64 x\n')
    text = bag.message_definition('my_msgs/msg/A', share_dirs=[tmp_path])
    assert text == ((pkg / 'A.msg').read_text() + SEP + 'MSG: my_msgs/B\nC c\n'
                    + SEP + 'MSG: my_msgs/C\nfloat64 x\n')


# ------------------------------------------------------------------------------------------
# QoS
# ------------------------------------------------------------------------------------------

_DEFAULT_QOS_YAML = """- history: keep_last
  depth: 10
  reliability: reliable
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false"""


def test_qos_yaml_as_rosbag2_jazzy_writes_it():
    assert bag.qos_profiles_yaml([bag.qos_dict()]) == _DEFAULT_QOS_YAML
    assert bag.qos_profiles_yaml([]) == '[]'
    # numeric values (metadata version 8: rmw enums) become version 9 names
    v8 = {'history': 3, 'depth': 0, 'reliability': 1, 'durability': 2,
          'deadline': {'sec': 9223372036, 'nsec': 854775807},
          'lifespan': {'sec': 10, 'nsec': 0}, 'liveliness': 1,
          'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
          'avoid_ros_namespace_conventions': False}
    text = bag.qos_profiles_yaml([v8, bag.qos_dict(
        'keep_all', 0, 'best_effort', 'transient_local', deadline=(1, 5),
        lifespan=2_500_000_000, liveliness='manual_by_topic',
        liveliness_lease_duration='unspecified')])
    loaded = yaml.safe_load(text)
    assert loaded[0]['history'] == 'unknown' and loaded[0]['durability'] == 'volatile'
    assert loaded[0]['lifespan'] == {'sec': 10, 'nsec': 0}
    assert loaded[1] == {
        'history': 'keep_all', 'depth': 0, 'reliability': 'best_effort',
        'durability': 'transient_local', 'deadline': {'sec': 1, 'nsec': 5},
        'lifespan': {'sec': 2, 'nsec': 500_000_000}, 'liveliness': 'manual_by_topic',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False}
    assert list(loaded[1]) == list(bag.qos_dict())  # rosbag2's key order
    from rosbags.rosbag2.metadata import parse_qos
    parsed = parse_qos(text)
    assert parsed[1].durability.name == 'TRANSIENT_LOCAL' and parsed[1].depth == 0
    with pytest.raises(BagError, match='reliability'):
        bag.qos_dict(reliability='sometimes')
    with pytest.raises(BagError, match='unknown keys'):
        bag.qos_profiles_yaml([{'histroy': 'keep_last'}])
