"""Tests of finger_common.bag: rosbag2-compatible bags read back by two independent readers.

CDR bytes come from the ``rosbags`` typestore (rclpy's serialize_message may pad with garbage on
Jazzy/Fast DDS); bags are read back with ``rosbags.rosbag2.Reader`` + ``deserialize_cdr`` (strict
about sizes) and with ``mcap`` + ``mcap_ros2``'s decoder, which decodes with our schema text.
"""
from __future__ import annotations

import dataclasses
import errno
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from finger_common import bag
from finger_common.bag import BagError, BagWriter

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
SEP = '\n' + '=' * 80 + '\n'
TYPES = {
    '/finger/state': 'sensor_msgs/msg/JointState',
    '/finger/pressure_cmd': 'sensor_msgs/msg/FluidPressure',
    '/finger/reference': 'trajectory_msgs/msg/JointTrajectory',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/finger/mesh': 'visualization_msgs/msg/Marker',
    '/clock': 'rosgraph_msgs/msg/Clock',
}


# ------------------------------------------------------------------------------------------
# messages
# ------------------------------------------------------------------------------------------

def _time(ns: int):
    return T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame: str = 'finger_base'):
    return T['std_msgs/msg/Header'](stamp=_time(ns), frame_id=frame)


def _msg(type_name: str, i: int, ns: int):
    f = np.float64
    if type_name == 'sensor_msgs/msg/JointState':
        return T[type_name](header=_header(ns), name=['tip_angle'],
                            position=np.array([0.01 * i], dtype=f),
                            velocity=np.array([-0.5 + i], dtype=f),
                            effort=np.array([], dtype=f))
    if type_name == 'sensor_msgs/msg/FluidPressure':
        return T[type_name](header=_header(ns), fluid_pressure=1000.0 * i + 0.25, variance=0.0)
    if type_name == 'trajectory_msgs/msg/JointTrajectory':
        point = T['trajectory_msgs/msg/JointTrajectoryPoint']
        dur = T['builtin_interfaces/msg/Duration']
        return T[type_name](header=_header(ns), joint_names=['tip_angle'], points=[
            point(positions=np.array([0.1 * i + k * 0.05], dtype=f),
                  velocities=np.array([], dtype=f), accelerations=np.array([], dtype=f),
                  effort=np.array([], dtype=f),
                  time_from_start=dur(sec=0, nanosec=50_000_000 * k)) for k in range(3)])
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        status = T['diagnostic_msgs/msg/DiagnosticStatus']
        kv = T['diagnostic_msgs/msg/KeyValue']
        return T[type_name](header=_header(ns), status=[status(
            level=i % 3, name='finger_sim: solver',
            message=f'ok step {i}', hardware_id='sim',
            values=[kv(key='real_time_factor', value=f'{1.5 + i:.3f}'),
                    kv(key='iterations', value=str(i))])])
    if type_name == 'visualization_msgs/msg/Marker':
        g = 'geometry_msgs/msg/'
        rgba = T['std_msgs/msg/ColorRGBA']
        return T[type_name](
            header=_header(ns), ns='finger', id=i, type=11, action=0,
            pose=T[g + 'Pose'](position=T[g + 'Point'](x=0.0, y=0.1 * i, z=0.0),
                               orientation=T[g + 'Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=T[g + 'Vector3'](x=1.0, y=1.0, z=1.0),
            color=rgba(r=0.25, g=0.5, b=0.625, a=1.0),  # exact in float32
            lifetime=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
            frame_locked=True,
            points=[T[g + 'Point'](x=0.001 * k, y=0.002 * k + i, z=0.0) for k in range(6)],
            colors=[rgba(r=1.0, g=0.0, b=0.0, a=0.5)],
            texture_resource='',
            texture=T['sensor_msgs/msg/CompressedImage'](
                header=_header(ns), format='', data=np.array([1, 2, 3], dtype=np.uint8)),
            uv_coordinates=[T['visualization_msgs/msg/UVCoordinate'](u=0.5, v=0.25)],
            text='', mesh_resource='',
            mesh_file=T['visualization_msgs/msg/MeshFile'](
                filename='', data=np.array([], dtype=np.uint8)),
            mesh_use_embedded_materials=False)
    if type_name == 'rosgraph_msgs/msg/Clock':
        return T[type_name](clock=_time(ns))
    raise AssertionError(type_name)


def _plain(obj):
    """rosbags objects and mcap_ros2 decoded objects -> comparable Python values."""
    if isinstance(obj, np.ndarray):
        return [_plain(x) for x in obj.tolist()]
    if isinstance(obj, (bytes, bytearray)):
        return list(obj)
    if isinstance(obj, (list, tuple)):
        return [_plain(x) for x in obj]
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if dataclasses.is_dataclass(obj):  # rosbags: the message's fields, not its constants
        return {name: _plain(getattr(obj, name)) for name, _ in TS.fielddefs[obj.__msgtype__][1]}
    if hasattr(obj, '__slots__') and not isinstance(obj, (str, int, float, bool)):
        return {k: _plain(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, float):
        return float(obj)
    return obj


def _record(path: Path, *, n: int = 4, compression=None, chunk_size=1024 * 1024,
            t0: int = 1_700_000_000_000_000_000, close: bool = True, **kw):
    """Write ``n`` messages per topic; return the writer and [(topic, log, pub, bytes, msg)]."""
    written = []
    w = BagWriter(path, compression=compression, chunk_size=chunk_size, **kw)
    for topic, type_name in TYPES.items():
        w.add_topic(topic, type_name, qos_profiles=[bag.qos_dict(
            durability='transient_local' if topic == '/clock' else 'volatile')])
    for i in range(n):
        for k, (topic, type_name) in enumerate(TYPES.items()):
            log = t0 + i * 50_000_000 + k * 1000
            msg = _msg(type_name, i, log - 500)
            data = bytes(TS.serialize_cdr(msg, type_name))
            w.write(topic, data, log, log - 500)
            written.append((topic, log, log - 500, data, msg))
    if close:
        w.close()
    return w, written


def _read_rosbags(path: Path):
    with Reader(path) as reader:
        out = []
        for conn, timestamp, raw in reader.messages():
            out.append((conn.topic, timestamp, bytes(raw), TS.deserialize_cdr(raw, conn.msgtype)))
        return out, reader


def _read_mcap(mcap_path: Path):
    with open(mcap_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = [(ch.topic, m.log_time, m.publish_time, bytes(m.data), dec)
               for _, ch, m, dec in reader.iter_decoded_messages()]
        return out


def _check_messages(path: Path, written, mcap_name: str | None = None):
    got, _ = _read_rosbags(path)
    assert len(got) == len(written)
    for (topic, log, _, data, msg), (g_topic, g_time, g_raw, g_msg) in zip(written, got):
        assert (g_topic, g_time, g_raw) == (topic, log, data)
        assert _plain(g_msg) == _plain(msg)
    mcap_path = path / (mcap_name or f'{path.name}_0.mcap')
    got = _read_mcap(mcap_path)
    assert len(got) == len(written)
    for (topic, log, pub, data, msg), (g_topic, g_log, g_pub, g_raw, g_dec) in zip(written, got):
        assert (g_topic, g_log, g_pub, g_raw) == (topic, log, pub, data)
        assert _plain(g_dec) == _plain(msg)


# ------------------------------------------------------------------------------------------
# message definitions
# ------------------------------------------------------------------------------------------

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


# ------------------------------------------------------------------------------------------
# writing and reading back
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('compression', [None, 'zstd', 'lz4'])
def test_round_trip_with_both_readers(tmp_path, compression):
    path = tmp_path / 'run1'
    w, written = _record(path, n=5, compression=compression, chunk_size=2048,
                         custom_data={'controller': 'fmc', 'seed': '3'},
                         metadata={'finger_run': {'config': 'lockstep', 'dt': '0.05'}})
    assert sorted(os.listdir(path)) == ['metadata.yaml', 'run1_0.mcap']
    assert w.message_counts == {t: 5 for t in TYPES}
    _check_messages(path, written)

    # metadata.yaml: version 9, rosbag2's keys in rosbag2's order
    text = (path / 'metadata.yaml').read_text()
    assert not text.endswith('\n')  # yaml-cpp writes no final newline
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    logs = [x[1] for x in written]
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == len(written)
    assert info['starting_time'] == {'nanoseconds_since_epoch': min(logs)}
    assert info['duration'] == {'nanoseconds': max(logs) - min(logs)}
    assert info['relative_file_paths'] == ['run1_0.mcap']
    assert info['files'] == [{'path': 'run1_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': min(logs)},
                              'duration': {'nanoseconds': max(logs) - min(logs)},
                              'message_count': len(written)}]
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['custom_data'] == {'controller': 'fmc', 'seed': '3'}
    assert info['ros_distro'] == (os.environ.get('ROS_DISTRO') or 'jazzy')
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(TYPES)
    for name, entry in topics.items():
        meta = entry['topic_metadata']
        assert list(meta) == ['name', 'type', 'serialization_format', 'offered_qos_profiles',
                              'type_description_hash']
        assert entry['message_count'] == 5
        assert meta['type'] == TYPES[name] and meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == bag.type_hash(TYPES[name])
        assert meta['offered_qos_profiles'] == [bag.qos_dict(
            durability='transient_local' if name == '/clock' else 'volatile')]

    # The MCAP side, read by mcap itself.
    with open(path / 'run1_0.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == 'ros2' and 'finger_common.bag' in header.library
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(written)
        assert {s.name for s in summary.schemas.values()} == set(TYPES.values())
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == bag.message_definition(schema.name)
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            assert channel.metadata['topic_type_hash'] == bag.type_hash(TYPES[channel.topic])
            assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == \
                topics[channel.topic]['topic_metadata']['offered_qos_profiles']
            seqs = [m.sequence for _, ch, m in reader.iter_messages(topics=[channel.topic])]
            assert seqs == list(range(5))
        assert len(summary.chunk_indexes) > 1
        assert {c.compression for c in summary.chunk_indexes} == {compression or ''}
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    assert records['finger_run'] == {'config': 'lockstep', 'dt': '0.05'}
    serialized = records['rosbag2']['serialized_metadata']
    assert yaml.safe_load(serialized) == info
    assert text == 'rosbag2_bagfile_information:\n' + '\n'.join(
        '  ' + line for line in serialized.split('\n'))


def test_context_manager_and_empty_bag(tmp_path):
    with BagWriter(tmp_path / 'empty') as w:
        w.add_topic('/finger/state', 'sensor_msgs/msg/JointState')
    info = yaml.safe_load((tmp_path / 'empty' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['message_count'] == 0
    # rosbag2 writes nanoseconds::max() as the start of a bag without messages
    assert info['starting_time']['nanoseconds_since_epoch'] == 2**63 - 1
    assert info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'] == []
    assert info['custom_data'] is None
    with Reader(tmp_path / 'empty') as reader:
        assert reader.message_count == 0
        assert [c.topic for c in reader.connections] == ['/finger/state']
    # an existing empty folder is fine
    (tmp_path / 'given').mkdir()
    with BagWriter(tmp_path / 'given') as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        clock = 'rosgraph_msgs/msg/Clock'
        w.write('/clock', bytes(TS.serialize_cdr(_msg(clock, 0, 5), clock)), 5)
    assert _read_rosbags(tmp_path / 'given')[0][0][:2] == ('/clock', 5)


def test_writer_errors(tmp_path):
    busy = tmp_path / 'busy'
    busy.mkdir()
    (busy / 'x').write_text('x')
    with pytest.raises(BagError, match=r'busy.*not empty'):
        BagWriter(busy)
    blocker = tmp_path / 'file'
    blocker.write_text('a file')
    with pytest.raises(BagError) as err:
        BagWriter(blocker / 'sub')
    assert str(blocker / 'sub') in str(err.value) and 'Not a directory' in str(err.value)
    assert '\n' not in str(err.value)
    with pytest.raises(BagError, match='not a folder'):
        BagWriter(blocker)
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'c', compression='gzip')

    w = BagWriter(tmp_path / 'ok')
    with pytest.raises(BagError, match='finger_msgs/msg/Missing'):
        w.add_topic('/x', 'finger_msgs/msg/Missing')
    with pytest.raises(BagError, match='not added'):
        w.write('/x', b'\0\1\0\0', 1)
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')  # same again: nothing happens
    with pytest.raises(BagError, match='already added'):
        w.add_topic('/clock', 'std_msgs/msg/Header')
    w.close()
    with pytest.raises(BagError, match='closed'):
        w.write('/clock', b'', 1)


def test_writes_from_several_threads(tmp_path):
    import threading
    clock = 'rosgraph_msgs/msg/Clock'
    w = BagWriter(tmp_path / 'mt', chunk_size=4096)
    topics = [f'/finger{k}/clock' for k in range(4)]
    for topic in topics:
        w.add_topic(topic, clock)

    def record(k):
        for i in range(200):
            ns = 1_000_000 * i + k
            w.write(topics[k], bytes(TS.serialize_cdr(_msg(clock, i, ns), clock)), ns)

    threads = [threading.Thread(target=record, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    w.close()
    got, _ = _read_rosbags(tmp_path / 'mt')
    assert len(got) == 800
    for topic, log, _, msg in got:
        assert msg.clock.sec * 10**9 + msg.clock.nanosec == log
    assert w.message_counts == w.counts == {t: 200 for t in topics}


def _disk_full_after(monkeypatch, budget: int):
    """Every write through bag._os_write succeeds until ``budget`` bytes, then ENOSPC."""
    state = {'left': budget}
    real = os.write

    def write(fd, data):
        if state['left'] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = real(fd, bytes(data[:state['left']]))
        state['left'] -= n
        return n

    monkeypatch.setattr(bag, '_os_write', write)
    return state


def test_disk_full_at_start_leaves_nothing(tmp_path, monkeypatch):
    _disk_full_after(monkeypatch, 0)
    with pytest.raises(BagError) as err:
        BagWriter(tmp_path / 'full')
    msg = str(err.value)
    assert str(tmp_path / 'full') in msg and 'No space left on device' in msg
    assert not (tmp_path / 'full').exists()


def test_disk_full_while_recording_is_loud_and_repairable(tmp_path, monkeypatch):
    path = tmp_path / 'full'
    w = BagWriter(path, chunk_size=1024)
    for topic, type_name in TYPES.items():
        w.add_topic(topic, type_name)
    state = _disk_full_after(monkeypatch, 60_000)  # the schemas alone take ~20 kB
    written = []
    with pytest.raises(BagError) as err:
        for i in range(200):
            for k, (topic, type_name) in enumerate(TYPES.items()):
                data = bytes(TS.serialize_cdr(_msg(type_name, i, 10 * i + k), type_name))
                w.write(topic, data, 10 * i + k)
                written.append((topic, 10 * i + k, data))
    msg = str(err.value)
    assert str(path) in msg and 'No space left on device' in msg and 'repair' in msg
    assert '\n' not in msg
    assert state['left'] <= 0
    with pytest.raises(BagError, match='No space left'):
        w.close()
    assert not (path / 'metadata.yaml').exists()  # never a bag that looks complete
    monkeypatch.undo()
    result = bag.repair(path)
    got, _ = _read_rosbags(path)
    assert 0 < len(got) == result['message_count'] < len(written)
    assert [(t, ts_, raw) for t, ts_, raw, _ in got] == written[:len(got)]


def test_disk_full_on_metadata_yaml(tmp_path, monkeypatch):
    path = tmp_path / 'meta'
    w, _ = _record(path, n=2, close=False)
    real = os.write

    def write(fd, data):
        if os.readlink(f'/proc/self/fd/{fd}').endswith('.tmp'):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(bag, '_os_write', write)
    with pytest.raises(BagError, match=r'metadata\.yaml.*No space left'):
        w.close()
    assert sorted(os.listdir(path)) == ['meta_0.mcap']  # no metadata.yaml, no temporary file


# ------------------------------------------------------------------------------------------
# repair
# ------------------------------------------------------------------------------------------

def _chunk_spans(mcap_path: Path):
    """(start, end) byte offsets of every chunk record, read without the summary."""
    spans = []
    with open(mcap_path, 'rb') as f:
        f.seek(8)
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = head[0], int.from_bytes(head[1:], 'little')
            start = f.tell() - 9
            f.seek(length, 1)
            if op == 0x06:
                spans.append((start, f.tell()))
            if op == 0x02:
                break
    return spans


@pytest.mark.parametrize('compression', [None, 'zstd'])
def test_repair_truncated_mid_chunk(tmp_path, compression):
    path = tmp_path / 'killed'
    w, written = _record(path, n=40, compression=compression, chunk_size=1500, close=False)
    w.abort()  # the chunk in progress dies with the process, as under SIGKILL
    mcap_path = path / 'killed_0.mcap'
    full = mcap_path.read_bytes()
    spans = _chunk_spans(mcap_path)
    assert len(spans) >= 6
    start, end = spans[4]
    cut = (start + end) // 2
    # the messages of the four complete chunks, as the readers must see them after repair
    whole = tmp_path / 'whole.mcap'
    whole.write_bytes(full[:start])
    kept = []
    with open(whole, 'rb') as f:
        try:
            for rec in StreamReader(f).records:
                if type(rec).__name__ == 'Message':
                    kept.append((rec.log_time, bytes(rec.data)))
        except Exception:
            pass
    assert 0 < len(kept) < len(written)
    mcap_path.write_bytes(full[:cut])

    result = bag.repair(path)
    assert result['message_count'] == len(kept)
    assert result['bytes_discarded'] == cut - start
    assert result['files'][0]['repaired'] and result['files'][0]['damaged_copy']
    assert (path / 'killed_0.mcap.damaged').read_bytes() == full[:cut]
    expected = [x for x in written if (x[1], x[3]) in set(kept)]
    assert len(expected) == len(kept)
    _check_messages(path, expected)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == result['messages']
    assert sum(counts.values()) == len(kept)
    assert info['version'] == 9
    assert all(t['topic_metadata']['offered_qos_profiles'] for t in
               info['topics_with_message_count'])
    with open(mcap_path, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {compression or ''}
        assert 'rosbag2' in {m.name for m in reader.iter_metadata()}
    # a second repair finds an intact file and changes nothing in it
    again = bag.repair(path)
    assert not again['files'][0]['repaired'] and again['message_count'] == len(kept)


def test_repair_file_copied_before_close(tmp_path):
    path = tmp_path / 'rec'
    w, written = _record(path, n=30, chunk_size=1200, close=False,
                         metadata={'finger_run': {'controller': 'pi'}})
    w.flush()  # everything so far reaches the file
    snapshot = (path / 'rec_0.mcap').read_bytes()
    w.close()
    crashed = tmp_path / 'crashed'
    crashed.mkdir()
    (crashed / 'crashed_0.mcap').write_bytes(snapshot)
    result = bag.repair(crashed)
    assert result['bytes_discarded'] == 0
    assert result['messages'] == {t: 30 for t in TYPES}
    _check_messages(crashed, written, 'crashed_0.mcap')
    with open(crashed / 'crashed_0.mcap', 'rb') as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert records['finger_run'] == {'controller': 'pi'}


def test_repair_errors(tmp_path):
    empty = tmp_path / 'nothing'
    empty.mkdir()
    (empty / 'notes.txt').write_text('hi')
    with pytest.raises(BagError, match='no .mcap file'):
        bag.repair(empty)
    fake = tmp_path / 'fake'
    fake.mkdir()
    (fake / 'fake_0.mcap').write_bytes(b'SQLite format 3\0' + bytes(100))
    with pytest.raises(BagError, match='not an MCAP file'):
        bag.repair(fake)
    with pytest.raises(BagError, match='no such bag folder'):
        bag.repair(tmp_path / 'missing')
    zero = tmp_path / 'zero'
    zero.mkdir()
    (zero / 'zero_0.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='empty'):
        bag.repair(zero)
    stub = tmp_path / 'stub'
    stub.mkdir()
    (stub / 'stub_0.mcap').write_bytes(b'\x89MCAP0\r\n\x01\x20')
    with pytest.raises(BagError, match='header'):
        bag.repair(stub)


# ------------------------------------------------------------------------------------------
# reading (the one reader of the stack)
# ------------------------------------------------------------------------------------------

def _split_bag(tmp_path: Path, suffixes, n: int = 2):
    """One folder holding the files of len(suffixes) recordings, one after the other in time,
    named split_<suffix>.mcap, without metadata.yaml; returns the folder and each file's messages."""
    folder = tmp_path / 'split'
    folder.mkdir()
    parts = []
    for k, suffix in enumerate(suffixes):
        part = tmp_path / f'part{k}'
        _, written = _record(part, n=n, t0=1_700_000_000_000_000_000 + k * 10**9)
        (part / f'part{k}_0.mcap').rename(folder / f'split_{suffix}.mcap')
        parts.append(written)
    return folder, parts


def test_reader_reads_every_file_of_a_bag_in_split_order(tmp_path):
    folder, parts = _split_bag(tmp_path, ['0', '10', '2'])
    reader = bag.BagReader(folder)
    assert [p.name for p in reader.files] == ['split_0.mcap', 'split_2.mcap', 'split_10.mcap']
    assert reader.topics() == TYPES
    expected = parts[0] + parts[2] + parts[1]
    got = list(reader.messages())
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, bytes(m.data)) for m in got] == \
        [(topic, log, pub, data) for topic, log, pub, data, _ in expected]
    assert all(m.message is None and m.type == TYPES[m.topic] for m in got)
    # metadata.yaml's relative_file_paths, where present, give the order
    order = ['split_10.mcap', 'split_0.mcap', 'split_2.mcap']
    (folder / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'relative_file_paths': order}}))
    assert [p.name for p in bag.BagReader(folder).files] == order
    (folder / 'split_2.mcap').unlink()
    with pytest.raises(BagError, match=r'metadata\.yaml lists split_2\.mcap'):
        bag.BagReader(folder)


def test_reader_filters_topics_and_decodes(tmp_path):
    path = tmp_path / 'one'
    _, written = _record(path, n=3)
    wanted = ['/finger/state', '/clock']
    for source in (path, path / 'one_0.mcap'):  # the folder or its file
        got = list(bag.BagReader(source).messages(wanted, decode=True))
        expected = [w for w in written if w[0] in wanted]
        assert [(m.topic, m.log_time_ns, bytes(m.data)) for m in got] == \
            [(topic, log, data) for topic, log, _, data, _ in expected]
        assert [_plain(m.message) for m in got] == [_plain(w[4]) for w in expected]
        assert {m.schema.name for m in got} == {TYPES[t] for t in wanted}
    assert list(bag.BagReader(path).messages(['/nobody'])) == []
    names = [name for name, _ in bag.BagReader(path).metadata()]
    assert names == ['rosbag2']


def test_reader_names_a_cut_file_in_one_line(tmp_path):
    path = tmp_path / 'cut'
    _record(path, n=40, chunk_size=1500)
    mcap_path = path / 'cut_0.mcap'
    mcap_path.write_bytes(mcap_path.read_bytes()[: mcap_path.stat().st_size // 2])
    reader = bag.BagReader(path)
    for read in (reader.topics, lambda: list(reader.messages())):
        with pytest.raises(BagError) as err:
            read()
        assert str(mcap_path) in str(err.value) and '\n' not in str(err.value)
    # front to back, without the summary: the complete chunks first, then the error at the cut
    got = []
    with pytest.raises(BagError, match='cut or damaged'):
        for m in reader.messages(log_time_order=False):
            got.append(m)
    assert 0 < len(got) < 40 * len(TYPES)


def test_reader_refuses_what_is_not_a_bag(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        bag.BagReader(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match=r'no \.mcap file'):
        bag.BagReader(tmp_path / 'empty')
    (tmp_path / 'fake.mcap').write_bytes(b'SQLite format 3\0' + bytes(100))
    with pytest.raises(BagError) as err:
        list(bag.BagReader(tmp_path / 'fake.mcap').messages())
    assert 'fake.mcap' in str(err.value) and '\n' not in str(err.value)
