"""`finger bag info` and `finger bag repair`: what a bag's files hold against its metadata, and its repair."""
from __future__ import annotations

import sys
from pathlib import Path


def rebuild_unclosed(bag: Path) -> str:
    """A bag folder whose recording did not close (its MCAP files, no metadata.yaml): its metadata
    rebuilt from the files (``finger bag repair``'s code: every intact message kept, what was kept
    recorded, so that every reader then treats the bag as partial). The one line that says so, or
    "" when there was nothing to rebuild. A bag still being recorded is left alone (BagError)."""
    from finger_common.bag import METADATA_FILENAME, mcap_files, repair

    bag = Path(bag)
    if not bag.is_dir() or (bag / METADATA_FILENAME).exists() or not mcap_files(bag):
        return ""
    summary = repair(bag)
    rewritten = [f["file"] for f in summary["files"] if f["repaired"]]
    return (f"{bag}: no {METADATA_FILENAME} (the recording did not close): rebuilt it from the MCAP files, "
            f"{summary['kept'].describe()}" + (f"; rewritten: {', '.join(rewritten)} (the originals kept as "
                                                 f"*.damaged)" if rewritten else ""))


def bag_info(path: Path) -> tuple[str, bool]:
    """What the bag's files hold (read to their end), beside what its metadata.yaml claims; and
    whether the two agree and every file read whole."""
    import yaml

    from finger_common.bag import BagError, BagReader
    from finger_common.bag.reader import read_metadata
    from finger_common.files import InputFileError

    reader = BagReader(path)
    counts: dict[str, int] = {}
    times, damage = [], None
    try:
        for m in reader.messages(log_time_order=False):
            counts[m.topic] = counts.get(m.topic, 0) + 1
            times.append(m.log_time_ns)
    except BagError as exc:
        damage = str(exc)
    claimed, note, meta = {}, "", {}
    try:
        meta = read_metadata(Path(path))["rosbag2_bagfile_information"]
        claimed = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in meta["topics_with_message_count"]}
        note = metadata_disagrees(meta, times, cut=damage is not None)
    except FileNotFoundError:
        note = "no metadata.yaml (the recording did not close: `finger bag repair`)"
    except (OSError, yaml.YAMLError, TypeError, KeyError, ValueError) as exc:
        why = str(exc).split(": ", 1)[-1] if isinstance(exc, InputFileError) else type(exc).__name__
        note = f"metadata.yaml unreadable ({why}): `finger bag repair` rewrites it"
    span = f"{(max(times) - min(times)) * 1e-9:.2f} s" if times else "empty"
    lines = [f"bag {path}: {len(reader.files)} file(s) ({', '.join(f.name for f in reader.files)}), {sum(counts.values())} "
             f"messages over {span}"]
    ok = damage is None and not note
    for topic in sorted(set(counts) | set(claimed)):
        mark = "" if claimed.get(topic) == counts.get(topic) or not claimed else f"  (metadata.yaml says {claimed.get(topic, 0)})"
        ok = ok and not mark
        lines.append(f"  {topic}: {counts.get(topic, 0)}{mark}")
    if damage:
        lines.append(f"  damaged: {damage}; the counts above are what reads before it (`finger bag repair`)")
    if note:
        lines.append(f"  {note}")
    kept = reader.kept()
    if kept is not None:
        ok = ok and not kept.partial
        lines.append(f"  {'PARTIAL: ' if kept.partial else ''}{kept.describe()}"
                     + ("; readers refuse it (finger evaluate --allow-partial marks it PARTIAL)" if kept.partial else ""))
    return "\n".join(lines), ok


def metadata_disagrees(meta: dict, times: list[int], cut: bool = False) -> str:
    """Why metadata.yaml cannot describe these MCAP files (another storage, a wrong span; the span
    unless a file is ``cut``), or ""."""
    from finger_common.bag import STORAGE_IDENTIFIER

    storage = meta.get("storage_identifier")
    if storage != STORAGE_IDENTIFIER:
        return (f"metadata.yaml says storage_identifier {storage!r}, but the files are MCAP: it is not this bag's "
                "metadata (`finger bag repair` rewrites it)")
    duration = (meta.get("duration") or {}).get("nanoseconds") if isinstance(meta.get("duration"), dict) else None
    span = max(times) - min(times) if times else 0
    if not isinstance(duration, int) or (duration != span and not cut):
        return (f"metadata.yaml says duration {duration!r} ns, but the files' messages span {span} ns: it is not "
                "this bag's metadata (`finger bag repair` rewrites it)")
    return ""


def cmd_bag(args) -> int:
    from finger_common.bag import BagError, repair

    try:
        if args.action == "repair":
            summary = repair(args.path)
            files = ", ".join(f"{f['file']} ({'rewritten, the original kept as ' + f['damaged_copy'] if f['repaired'] else 'intact'})"
                              for f in summary["files"])
            kept = summary["kept"]
            print(f"repaired {args.path}: {kept.describe()}; {files}"
                  + ("; PARTIAL: readers refuse it (finger evaluate --allow-partial marks it PARTIAL)" if kept.partial else ""))
            return 0
        note = rebuild_unclosed(args.path)
        if note:
            print(f"finger bag info: {note}", file=sys.stderr)
        text, ok = bag_info(args.path)
        print(text)
        return 0 if ok else 1
    except (BagError, OSError) as exc:
        print(f"finger bag {args.action}: {exc}", file=sys.stderr)
        return 2
