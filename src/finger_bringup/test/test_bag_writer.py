"""BagWriter: rosbag2-compatible bags read back by two independent readers, its errors, a full disk."""
from __future__ import annotations

import errno
import os

import pytest
import yaml
from bag_helpers import TS, TYPES, check_messages, read_rosbags, record_bag, sample_msg
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from finger_common import bag
from finger_common.bag import BagError, BagWriter


@pytest.mark.parametrize('compression', [None, 'zstd', 'lz4'])
def test_round_trip_with_both_readers(tmp_path, compression):
    path = tmp_path / 'run1'
    w, written = record_bag(path, n=5, compression=compression, chunk_size=2048,
                         custom_data={'controller': 'fmc', 'seed': '3'},
                         metadata={'finger_run': {'config': 'lockstep', 'dt': '0.05'}})
    assert sorted(os.listdir(path)) == ['metadata.yaml', 'run1_0.mcap']
    assert w.message_counts == {t: 5 for t in TYPES}
    check_messages(path, written)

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
        w.write('/clock', bytes(TS.serialize_cdr(sample_msg(clock, 0, 5), clock)), 5)
    assert read_rosbags(tmp_path / 'given')[0][0][:2] == ('/clock', 5)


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
            w.write(topics[k], bytes(TS.serialize_cdr(sample_msg(clock, i, ns), clock)), ns)

    threads = [threading.Thread(target=record, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    w.close()
    got, _ = read_rosbags(tmp_path / 'mt')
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
                data = bytes(TS.serialize_cdr(sample_msg(type_name, i, 10 * i + k), type_name))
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
    got, _ = read_rosbags(path)
    assert 0 < len(got) == result['message_count'] < len(written)
    assert [(t, ts_, raw) for t, ts_, raw, _ in got] == written[:len(got)]


def test_disk_full_on_metadata_yaml(tmp_path, monkeypatch):
    path = tmp_path / 'meta'
    w, _ = record_bag(path, n=2, close=False)
    real = os.write

    def write(fd, data):
        if os.readlink(f'/proc/self/fd/{fd}').endswith('.tmp'):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(bag, '_os_write', write)
    with pytest.raises(BagError, match=r'metadata\.yaml.*No space left'):
        w.close()
    assert sorted(os.listdir(path)) == ['meta_0.mcap']  # no metadata.yaml, no temporary file


@pytest.mark.parametrize('when', ['before a flush', 'before close'])
def test_a_bag_folder_deleted_while_recording_is_put_back_whole(tmp_path, when):
    import shutil

    path = tmp_path / 'deleted'
    w, written = record_bag(path, n=6, chunk_size=512, close=False)
    w.flush()
    shutil.rmtree(path)  # a user cleaning up bags/ while a run records
    if when == 'before a flush':
        w.flush()
        assert w.restored == 1 and (path / 'deleted_0.mcap').exists()
        shutil.rmtree(path)  # and again
    w.close()
    assert w.restored == (2 if when == 'before a flush' else 1)
    assert sorted(os.listdir(path)) == ['deleted_0.mcap', 'metadata.yaml']
    check_messages(path, written)
