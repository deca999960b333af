"""The sha256 a controller file's sidecar (model.json, policy.json) records of the binary beside it,
so that a damaged or swapped binary is refused with one line instead of loading as another model."""
from __future__ import annotations

import hashlib
from pathlib import Path


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def mismatch(path: Path, recorded: str | None, sidecar: str) -> str | None:
    """Why ``path`` is not the file ``sidecar`` describes, or None (also when nothing was recorded:
    files written before checksums were)."""
    if recorded is None:
        return None
    actual = sha256_of(path)
    if actual != recorded:
        return (f"sha256 {actual[:12]}... differs from the {recorded[:12]}... that {sidecar} records: "
                f"the file was damaged or replaced")
    return None
