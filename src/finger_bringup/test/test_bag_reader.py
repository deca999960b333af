"""Reading bags back: a killed recording repaired, and BagReader (the one reader of the stack)."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from bag_helpers import TYPES, check_messages, plain, record_bag
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from finger_common import bag
from finger_common.bag import BagError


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
    w, written = record_bag(path, n=40, compression=compression, chunk_size=1500, close=False)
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
    check_messages(path, expected)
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
    w, written = record_bag(path, n=30, chunk_size=1200, close=False,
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
    check_messages(crashed, written, 'crashed_0.mcap')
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
        _, written = record_bag(part, n=n, t0=1_700_000_000_000_000_000 + k * 10**9)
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
    _, written = record_bag(path, n=3)
    wanted = ['/finger/state', '/clock']
    for source in (path, path / 'one_0.mcap'):  # the folder or its file
        got = list(bag.BagReader(source).messages(wanted, decode=True))
        expected = [w for w in written if w[0] in wanted]
        assert [(m.topic, m.log_time_ns, bytes(m.data)) for m in got] == \
            [(topic, log, data) for topic, log, _, data, _ in expected]
        assert [plain(m.message) for m in got] == [plain(w[4]) for w in expected]
        assert {m.schema.name for m in got} == {TYPES[t] for t in wanted}
    assert list(bag.BagReader(path).messages(['/nobody'])) == []
    names = [name for name, _ in bag.BagReader(path).metadata()]
    assert names == ['rosbag2']


def test_reader_names_a_cut_file_in_one_line(tmp_path):
    path = tmp_path / 'cut'
    record_bag(path, n=40, chunk_size=1500)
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


REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"


def _uncompressed_copy(tmp_path) -> Path:
    """bags/pi_reference rewritten without compression, so changed bytes stay changed bytes."""
    out = tmp_path / "raw"
    reader = bag.BagReader(REFERENCE_BAG)
    with bag.BagWriter(out, compression=None, chunk_size=64 * 1024) as writer:
        for topic, type_name in reader.topics().items():
            writer.add_topic(topic, type_name)
        for m in reader.messages():
            writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    return out


def _damage_a_middle_chunk(folder: Path) -> None:
    mcap_path = next(folder.glob("*.mcap"))
    spans = _chunk_spans(mcap_path)
    start, end = spans[len(spans) // 2]
    data = bytearray(mcap_path.read_bytes())
    for i in range((start + end) // 2, (start + end) // 2 + 8):  # 8 bytes inside its records
        data[i] ^= 0x5A
    mcap_path.write_bytes(bytes(data))


def test_a_changed_byte_in_a_chunk_is_caught_by_its_crc_not_read_as_data(tmp_path):
    """8 changed bytes once read back as a 1.00 deg run with a 120 deg maximum, exit 0."""
    from finger_bringup.evaluate import EvaluationError, read_run

    folder = _uncompressed_copy(tmp_path)
    _damage_a_middle_chunk(folder)
    with pytest.raises(BagError, match="CRCValidationError"):
        list(bag.BagReader(folder).messages())
    with pytest.raises(EvaluationError, match="crc validation failed in Chunk"):
        read_run(folder)


def test_repair_keeps_every_intact_chunk_after_a_damaged_one(tmp_path):
    from finger_bringup.evaluate import EvaluationError, read_run

    folder = _uncompressed_copy(tmp_path)
    chunks = len(_chunk_spans(next(folder.glob("*.mcap"))))
    _damage_a_middle_chunk(folder)
    summary = bag.repair(folder)
    [report] = summary["files"]
    assert report["repaired"] and report["skipped_records"] == 1
    states = summary["messages"]["/finger/state"]
    assert 101 - states <= 101 // chunks + 10, f"kept {states} of 101 states: only the damaged chunk may go"
    with pytest.raises(EvaluationError, match=r"a partial run: \d+ of 101 samples \(0.00-5.00 s; missing "):
        read_run(folder)  # the simulator's last diagnostics, in a later chunk, still count its steps


def test_repair_refuses_a_bag_that_is_still_being_recorded(tmp_path):
    writer = bag.BagWriter(tmp_path / "live")
    writer.add_topic("/x", "std_msgs/msg/String")
    writer.write("/x", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00", 1)
    before = sorted(p.name for p in (tmp_path / "live").iterdir())
    with pytest.raises(BagError, match="is still being recorded .*: stop the recorder first; nothing was changed"):
        bag.repair(tmp_path / "live")
    assert sorted(p.name for p in (tmp_path / "live").iterdir()) == before
    writer.close()
    assert bag.repair(tmp_path / "live")["files"][0]["repaired"] is False  # closed: nothing to do
