"""A repaired bag stays partial: `finger bag repair` records what it kept (N of M messages, the spans
lost) in the metadata, and every reader refuses the bag or marks it PARTIAL, never giving the figures
of part of a run as the run's."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from finger_bringup.evaluate import EvaluationError, read_run
from finger_common.bag import REPAIR_KEY, BagReader, BagWriter, repair

REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"  # 100 steps, 101 states


def finger(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "finger_bringup.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def copy_of_reference(tmp_path: Path, name: str, keep=lambda m: True, chunk_size: int = 4096) -> Path:
    """bags/pi_reference rewritten (closed, with its metadata.yaml and run description) in small
    chunks, so that a cut anywhere keeps some states; only the messages ``keep`` takes."""
    reader = BagReader(REFERENCE_BAG)
    custom = yaml.safe_load((REFERENCE_BAG / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    with BagWriter(tmp_path / name, chunk_size=chunk_size, custom_data=custom) as writer:
        for topic, type_name in reader.topics().items():
            writer.add_topic(topic, type_name)
        for m in reader.messages():
            if keep(m):
                writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    return tmp_path / name


def cut_copy(tmp_path: Path, fraction: float) -> Path:
    """A closed copy of bags/pi_reference with its MCAP file cut to ``fraction`` of its bytes."""
    bag = copy_of_reference(tmp_path, f"cut{int(fraction * 100)}")
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * fraction)])
    return bag


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.75])
def test_a_cut_bag_once_repaired_is_refused_as_partial_and_marked_when_allowed(tmp_path, fraction):
    bag = cut_copy(tmp_path, fraction)
    summary = repair(bag)
    kept = summary["kept"]
    assert kept.partial and kept.of == 526 and kept.kept == summary["message_count"] < 526
    assert kept.topics["/finger/state"][1] == 101 and kept.missing and kept.missing[-1][1] == pytest.approx(2.134, abs=1e-3)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert {REPAIR_KEY, "run_name", "nodes"} <= set(info["custom_data"])  # the provenance kept beside it
    with pytest.raises(EvaluationError, match=r"a partial run: \d+ of 101 samples .*repaired bag: kept \d+ of 526"):
        read_run(bag)
    run = read_run(bag, allow_partial=True)
    assert run.name.endswith("repaired bag)") and "PARTIAL" in run.name and len(run.t) < 101

    refused = finger("evaluate", bag)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "a partial run" in refused.stderr and "Traceback" not in refused.stderr
    allowed = finger("evaluate", bag, "--allow-partial")
    assert allowed.returncode == 0 and "PARTIAL" in allowed.stdout
    info = finger("bag", "info", bag)
    assert info.returncode == 1 and "PARTIAL: repaired bag: kept" in info.stdout
    played = finger("play", bag)  # refused before anything is published
    assert played.returncode == 2 and len(played.stderr.strip().splitlines()) == 1, played.stderr
    assert "a partial run (repaired bag: kept" in played.stderr and "--allow-partial" in played.stderr


def test_a_partial_bag_replays_what_is_left_when_allowed(tmp_path):
    bag = cut_copy(tmp_path, 0.5)
    repair(bag)
    played = finger("play", bag, "--allow-partial", "--rate", "20", "--force", "--remap", "/finger:=/partial_replay")
    assert played.returncode == 0, played.stderr
    assert "replaying what is left" in played.stderr and "Traceback" not in played.stderr
    published = int(played.stdout.split()[1])
    assert 0 < published < 526, played.stdout


def unclosed_copy(tmp_path: Path, name: str) -> Path:
    """A copy of bags/pi_reference as a killed recorder leaves it: no metadata.yaml, its MCAP file
    ending in the middle of a chunk."""
    bag = cut_copy(tmp_path, 0.6)
    bag = bag.rename(tmp_path / name)
    (bag / "metadata.yaml").unlink()
    return bag


def test_a_read_of_an_unclosed_bag_rebuilds_its_metadata_and_keeps_it_partial(tmp_path):
    """evaluate, bag info and play each rebuild the metadata of a bag whose recording did not
    close, say so in one line, and then treat it as the partial run it is."""
    for command in (["evaluate"], ["bag", "info"], ["play"]):
        bag = unclosed_copy(tmp_path, "unclosed_" + command[-1])
        done = finger(*command, bag)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == (1 if command == ["bag", "info"] else 2), (command, done.stderr)
        assert "Traceback" not in done.stderr and lines, (command, done.stderr)
        assert "no metadata.yaml (the recording did not close): rebuilt it from the MCAP files, repaired bag: kept" \
            in lines[0], (command, lines)
        assert (bag / "metadata.yaml").is_file() and BagReader(bag).kept().partial
        said = done.stdout if command == ["bag", "info"] else lines[-1]
        assert ("PARTIAL: repaired bag" if command == ["bag", "info"] else "a partial run") in said, (command, said)
    allowed = finger("evaluate", unclosed_copy(tmp_path, "allowed"), "--allow-partial")
    assert allowed.returncode == 0 and "PARTIAL" in allowed.stdout, allowed.stderr


def test_the_repair_record_survives_a_second_repair_and_a_lost_metadata_yaml(tmp_path):
    bag = cut_copy(tmp_path, 0.5)
    first = repair(bag)["kept"]
    assert repair(bag)["kept"].to_text() == first.to_text()
    (bag / "metadata.yaml").unlink()  # the rewritten file's rosbag2 record still carries it
    assert repair(bag)["kept"].of == 526
    with pytest.raises(EvaluationError, match="a partial run"):
        read_run(bag)
    assert BagReader(next(bag.glob("*.mcap"))).kept().of == 526  # one file read alone


def test_a_split_bag_with_one_file_lost_once_repaired_is_partial(tmp_path):
    """Two files of one run, then the second lost: what is left is the first half of the run."""
    bag = tmp_path / "split"
    bag.mkdir()
    middle = list(BagReader(REFERENCE_BAG).messages())[263].log_time_ns
    for k, keep in enumerate((lambda m: m.log_time_ns < middle, lambda m: m.log_time_ns >= middle)):
        copy_of_reference(tmp_path, f"part{k}", keep).joinpath(f"part{k}_0.mcap").rename(bag / f"split_{k}.mcap")
    whole = repair(bag)["kept"]  # both files closed: metadata.yaml for the pair, nothing lost
    assert not whole.partial and whole.kept == 526
    assert read_run(bag).coverage.complete

    (bag / "split_1.mcap").unlink()
    refused = finger("evaluate", bag)
    assert refused.returncode == 2 and "lists split_1.mcap" in refused.stderr
    kept = repair(bag)["kept"]
    assert kept.partial and kept.missing_files == ["split_1.mcap"] and kept.of == 526 and kept.kept < 526
    with pytest.raises(EvaluationError, match=r"a partial run: \d+ of 101 samples .*files lost: split_1.mcap"):
        read_run(bag)
    assert "PARTIAL" in read_run(bag, allow_partial=True).name


def data_end_offset(mcap: Path) -> int:
    """Where the data section ends (the DataEnd record, opcode 0x0f), walking the records."""
    data, at = mcap.read_bytes(), 8
    while data[at] != 0x0F:
        at += 9 + int.from_bytes(data[at + 1:at + 9], "little")
    return at


def test_a_bag_whose_summary_alone_was_cut_evaluates_as_the_run(tmp_path):
    """Every message kept against the 526 metadata.yaml counts: the figures are the run's."""
    bag = tmp_path / "summary_cut"
    shutil.copytree(REFERENCE_BAG, bag)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: data_end_offset(mcap) + 20])
    kept = repair(bag)["kept"]
    assert (kept.kept, kept.of, kept.partial) == (526, 526, False)
    assert read_run(bag).coverage.complete
