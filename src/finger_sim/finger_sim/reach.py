"""The angles a finger can hold: its static tip angle at rest and at p_max.

The pressure is limited to [0, p_max], so no controller can hold the tip beyond these two angles;
a reference that asks for more is a mistake in the trajectory or the plant, and the reference
publisher warns about it. Found by stepping the simulator a run uses (its reduced model where
one applies) at the pressure until the angle settles; about 1 s on the physical finger, so the
result is cached per configuration in the user's cache folder.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from .config import FingerConfig

SETTLED_RAD = 1e-7
"""[rad] the angle has settled when it moves less than this in each of SETTLED_STEPS steps."""
SETTLED_STEPS = 3
MAX_STEPS = 4000


@dataclass(frozen=True)
class Reach:
    """Static tip angles [rad] at 0 Pa and at ``p_max`` [Pa] of one plant."""

    low: float
    high: float
    p_max: float


def settle(sim, pressure: float) -> float:
    """The tip angle [rad] `sim` settles on at a constant `pressure` [Pa], from rest (it is reset)."""
    angle, calm = sim.reset().tip_angle, 0
    for _ in range(MAX_STEPS):
        new = sim.step(pressure).observation.tip_angle
        calm = calm + 1 if abs(new - angle) < SETTLED_RAD else 0
        angle = new
        if calm >= SETTLED_STEPS:
            return angle
    raise RuntimeError(f"the tip did not settle at {pressure:g} Pa within {MAX_STEPS} steps")


def static_reach(config: FingerConfig, cache_dir: Path | None = None) -> Reach:
    """The plant's reach, from the cache when this configuration (and package) was seen before."""
    key = _key(config)
    path = (cache_dir or _cache_dir()) / "reach.json"
    try:
        cached = json.loads(path.read_text()).get(key)
        if cached is not None:
            return Reach(**cached)
    except (OSError, ValueError, TypeError):  # no cache yet, or a damaged one: compute again
        pass
    from .sim import FingerSim

    sim = FingerSim(config)  # built once (about 0.4 s on the physical finger), reset for each pressure
    reach = Reach(low=settle(sim, 0.0), high=settle(sim, config.limits.p_max), p_max=config.limits.p_max)
    _store(path, key, reach)
    return reach


def _cache_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "finger"


def _key(config: FingerConfig) -> str:
    """The configuration, this package's version and its shipped reduced models (what `rom_file: auto` picks from)."""
    from importlib import metadata

    try:
        version = metadata.version("finger_sim")
    except metadata.PackageNotFoundError:
        version = "source"
    roms = sorted((p.name, p.stat().st_size) for p in (Path(__file__).parent / "roms").glob("*"))
    text = json.dumps([config.to_dict(), version, roms], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _store(path: Path, key: str, reach: Reach) -> None:
    """Add `reach` to the cache; a cache that cannot be written is only a cost, never an error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            data = json.loads(path.read_text())
            data = data if isinstance(data, dict) else {}
        except (OSError, ValueError):
            data = {}
        data[key] = asdict(reach)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, path)
    except OSError:
        pass
