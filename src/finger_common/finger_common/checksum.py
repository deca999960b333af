"""The manifest a controller artefact carries over all of itself: the sha256 of its metadata's
content (an FMC YAML, model.json, policy.json) and of every binary beside it (model.pt,
policy.zip), so that a damaged, swapped or edited part is refused with one line instead of
loading as another controller. Hand-editing weights is a real use: ``finger sign PATH`` re-signs
an artefact on purpose."""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any, Callable, Iterable

from .files import BINARY_LIMIT, check_regular

#: the metadata key holding the manifest: ``{content: sha256, files: {name: sha256}}``
MANIFEST = "manifest"
_SHA256 = re.compile(r"[0-9a-f]{64}")


def sha256_of(path: Path, limit: int = BINARY_LIMIT) -> str:
    """The sha256 of a regular file of at most ``limit`` bytes (InputFileError otherwise)."""
    digest = hashlib.sha256()
    with open(check_regular(path, limit), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def content_sha256(data: dict) -> str:
    """The sha256 of ``data`` without its manifest, as canonical JSON: layout, key order and
    comments may change, no value may."""
    plain = {k: v for k, v in data.items() if k != MANIFEST}
    text = json.dumps(plain, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def signed(data: dict, folder: Path, files: Iterable[str] = (), roundtrip: Callable[[dict], dict] | None = None) -> dict:
    """``data`` with its manifest over itself and ``files`` (names in ``folder``). ``roundtrip``
    is the write-then-read of the file format, so that the hash is of what a reader will parse."""
    plain = {k: v for k, v in data.items() if k != MANIFEST}
    read_back = roundtrip(plain) if roundtrip else plain
    return {**plain, MANIFEST: {"content": content_sha256(read_back),
                                "files": {name: sha256_of(Path(folder) / name) for name in files}}}


def _hint(target: Path | str) -> str:
    return f"if that is what you want, sign it on purpose: `finger sign {target}`"


def manifest_problem(data: dict, where: Path, files: Iterable[str] = (), target: Path | str | None = None) -> str | None:
    """Why ``data`` (read from ``where``) and the ``files`` beside it are not what its manifest
    records, as one line naming the file and the field, or None. ``target`` is what ``finger
    sign`` takes (the folder or the file)."""
    target = where if target is None else target
    manifest = data.get(MANIFEST)
    if manifest is None:
        return (f"{where}: no {MANIFEST} (the sha256 of its content and of {', '.join(files) or 'itself'}): "
                f"not written by the trainer, or written before manifests; {_hint(target)}")
    if not isinstance(manifest, dict):
        return f"{where}: {MANIFEST} must be a mapping {{content, files}}, got {type(manifest).__name__} {manifest!r:.40}"
    content = manifest.get("content")
    if not isinstance(content, str) or not _SHA256.fullmatch(content):
        return f"{where}: {MANIFEST}.content must be a sha256 (64 lowercase hex digits), got {content!r:.80}"
    recorded = manifest.get("files")
    if not isinstance(recorded, dict):
        return f"{where}: {MANIFEST}.files must be a mapping of file name to sha256, got {recorded!r:.80}"
    for name in files:
        value = recorded.get(name)
        if not isinstance(value, str) or not _SHA256.fullmatch(value):
            return f"{where}: {MANIFEST}.files.{name} must be a sha256 (64 lowercase hex digits), got {value!r:.80}"
    if content_sha256(data) != content:
        return (f"{where}: its content differs from the sha256 its {MANIFEST} records: edited by hand or damaged; "
                f"{_hint(target)}")
    for name in files:
        actual = sha256_of(where.parent / name)
        if actual != recorded[name]:
            return (f"{where.parent / name}: sha256 {actual[:12]}... differs from the {recorded[name][:12]}... that "
                    f"{where.name} records: the file was damaged or replaced")
    return None


def files_of(data: Any) -> list[str]:
    """The binaries an artefact's metadata covers, by its schema."""
    schema = data.get("schema") if isinstance(data, dict) else None
    if schema == "lstm_inverse_model/1":
        return [str(data.get("weights") or "model.pt")]
    if schema == "rl_policy/1":
        return ["policy.zip"]
    return []


_SCHEMAS = ("fmc_weights/1", "lstm_inverse_model/1", "rl_policy/1")


class SignError(ValueError):
    """An artefact ``finger sign`` cannot sign; the message names it."""


def metadata_file(path: Path) -> Path:
    """The file holding an artefact's manifest: a folder's model.json or policy.json, the JSON
    beside a model.pt or policy.zip, or the FMC YAML (JSON) itself."""
    path = Path(path)
    if path.is_dir():
        found = [path / n for n in ("model.json", "policy.json") if (path / n).is_file()]
        if len(found) != 1:
            raise SignError(f"{path}: expected a model folder (model.json) or a policy folder (policy.json)")
        return found[0]
    if path.suffix in (".pt", ".zip"):
        return path.with_name("model.json" if path.suffix == ".pt" else "policy.json")
    return path


def _without_manifest_block(text: str) -> str:
    """A YAML text without its top-level ``manifest:`` block, every other line (comments too) kept."""
    out, skipping = [], False
    for line in text.splitlines(keepends=True):
        if re.match(rf"{MANIFEST}\s*:", line):
            skipping = True
            continue
        if skipping and line.strip() and not line[0].isspace():
            skipping = False
        if not skipping:
            out.append(line)
    body = "".join(out)
    return body if body.endswith("\n") or not body else body + "\n"


def sign(path: Path) -> Path:
    """Write ``path``'s manifest anew from what it holds now (a hand edit accepted on purpose);
    returns the file signed. A YAML file keeps its layout and comments."""
    import yaml

    from .files import read_text

    meta = metadata_file(path)
    text = read_text(meta, what="controller file")
    as_json = meta.suffix == ".json"
    try:
        data = json.loads(text) if as_json else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise SignError(f"{meta}: not valid {'JSON' if as_json else 'YAML'}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict) or data.get("schema") not in _SCHEMAS:
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise SignError(f"{meta}: schema {got!r} is none of {', '.join(_SCHEMAS)}: not a controller file to sign")
    try:
        manifest = signed(data, meta.parent, files_of(data))[MANIFEST]
    except (OSError, ValueError) as exc:
        raise SignError(f"{meta}: cannot sign it: {exc}") from None
    if as_json:
        new = json.dumps({**{k: v for k, v in data.items() if k != MANIFEST}, MANIFEST: manifest}, indent=2) + "\n"
    else:
        new = _without_manifest_block(text) + yaml.safe_dump({MANIFEST: manifest}, sort_keys=False)
        if manifest_problem(yaml.safe_load(new), meta, files_of(data)):
            raise SignError(f"{meta}: its YAML does not survive re-signing; write it with the trainer")  # pragma: no cover
    tmp = meta.with_name(f".{meta.name}.signing")
    tmp.write_text(new, encoding="utf-8")
    tmp.replace(meta)
    return meta
