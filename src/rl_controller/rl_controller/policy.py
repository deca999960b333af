"""The paper's plain RL controllers as deployable files and controller cores (no ROS).

An ``rl_policy/1`` folder holds ``policy.zip`` (the SB3 model as SB3 saves it, without its
replay buffer) and ``policy.json``:

    schema: rl_policy/1
    algorithm: ddpg | dqn | sac
    observation: [tip_angle, reference, pressure / p_max]   (the trainer's envs.py, observation "tip")
    action: {kind: continuous, bound: 5000.0} | {kind: discrete, increments: [...]}
    dt, p_max, provenance
    manifest: {content: <sha256 of the above>, files: {policy.zip: <sha256>}}

Every problem with a folder is one line naming it: PolicyFileError. An edited policy.json or a
replaced policy.zip is refused until signed again on purpose (``finger sign FOLDER``).
"""
from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from finger_common.checksum import manifest_problem, signed
from finger_common.files import BINARY_LIMIT, InputFileError, check_regular, read_text

SCHEMA = "rl_policy/1"
OBSERVATION = ["tip_angle", "reference", "pressure / p_max"]


class PolicyFileError(ValueError):
    """A policy folder that cannot be used; the message names it and the problem."""


@dataclass(frozen=True)
class PolicyState:
    pressure: float = 0.0


@dataclass
class PolicyController:
    """u_t = clip(u_{t-1} + increment(policy([theta_t, theta^r_t, u_{t-1} / p_max])), 0, p_max)."""

    model: object
    action: dict
    p_max: float
    provenance: dict = field(default_factory=dict)
    dt: float | None = None
    """[s] the control period it was trained at (None: not known, e.g. straight from training)."""

    @classmethod
    def from_model(cls, model, env) -> "PolicyController":
        action = (dict(kind="discrete", increments=[float(f) for f in env.increments]) if env.act_kind == "discrete"
                  else dict(kind="continuous", bound=float(env.action_bound)))
        return cls(model, action, float(env.p_max))

    def initial_state(self, pressure: float = 0.0) -> PolicyState:
        return PolicyState(float(pressure))

    def act(self, state: PolicyState, measurement: float, reference_preview) -> tuple[float, PolicyState]:
        obs = np.array([measurement, reference_preview[0], state.pressure / self.p_max], np.float32)
        a, _ = self.model.predict(obs, deterministic=True)
        if self.action["kind"] == "discrete":
            du = float(self.action["increments"][int(np.asarray(a).reshape(-1)[0])])
        else:
            du = float(np.clip(np.asarray(a, float).reshape(-1)[0], -1.0, 1.0)) * self.action["bound"]
        u = min(max(state.pressure + du, 0.0), self.p_max)
        return u, PolicyState(u)


def save_policy(folder: Path, model, env, provenance: dict) -> Path:
    """Written beside and renamed into place: a reader never sees half a policy."""
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "policy.zip", exclude=["replay_buffer"])
    algorithm = type(model).__name__.lower()
    controller = PolicyController.from_model(model, env)
    _write_metadata(tmp, dict(schema=SCHEMA, algorithm=algorithm, observation=OBSERVATION, action=controller.action,
                              dt=float(env.dt), p_max=float(env.p_max), provenance=provenance))
    if folder.exists():
        old = folder.with_name(f".{folder.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        folder.replace(old)
        tmp.replace(folder)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.replace(folder)
    return folder


def _write_metadata(folder: Path, meta: dict) -> None:
    """policy.json with its manifest over itself and policy.zip, renamed into place."""
    meta = signed(meta, folder, ["policy.zip"], roundtrip=lambda d: json.loads(json.dumps(d, default=str)))
    tmp = folder / ".policy.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    tmp.replace(folder / "policy.json")


def rewrite_provenance(folder: Path, provenance: dict) -> None:
    """The provenance replaced, the manifest signed anew."""
    meta = json.loads((Path(folder) / "policy.json").read_text())
    meta["provenance"] = provenance
    _write_metadata(Path(folder), meta)


def load_policy(folder) -> PolicyController:
    folder = Path(folder)
    if folder.name == "policy.json":
        folder = folder.parent
    meta_path, zip_path = folder / "policy.json", folder / "policy.zip"
    if not folder.is_dir():
        raise PolicyFileError(f"{folder}: no such policy folder (expected policy.json and policy.zip)")
    if not meta_path.exists():
        raise PolicyFileError(f"{folder}: no policy.json")
    try:
        meta = json.loads(read_text(meta_path, what="policy.json"))
    except InputFileError as exc:
        raise PolicyFileError(str(exc)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyFileError(f"{meta_path}: not valid JSON (truncated?): {str(exc).splitlines()[0]}") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        got = meta.get("schema") if isinstance(meta, dict) else type(meta).__name__
        raise PolicyFileError(f"{meta_path}: schema is {got!r}, this version reads {SCHEMA!r}")
    algorithm = meta.get("algorithm")
    if algorithm not in ("ddpg", "dqn", "sac"):
        raise PolicyFileError(f"{meta_path}: algorithm must be ddpg, dqn or sac, got {algorithm!r}")
    action = meta.get("action")
    if not isinstance(action, dict) or action.get("kind") not in ("continuous", "discrete"):
        raise PolicyFileError(f"{meta_path}: action must be {{kind: continuous, bound}} or {{kind: discrete, increments}}")
    numbers = [meta.get("p_max"), meta.get("dt")] + (
        [action.get("bound")] if action["kind"] == "continuous" else list(action.get("increments") or [None]))
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in numbers):
        raise PolicyFileError(f"{meta_path}: p_max, dt and the action's bound or increments must be finite numbers")
    if not (meta["p_max"] > 0 and meta["dt"] > 0):
        raise PolicyFileError(f"{meta_path}: p_max and dt must be > 0, got p_max {meta['p_max']!r}, dt {meta['dt']!r}")
    if meta.get("observation") != OBSERVATION:
        raise PolicyFileError(f"{meta_path}: observation must be {OBSERVATION}, got {meta.get('observation')!r}")
    if not zip_path.exists():
        raise PolicyFileError(f"{folder}: no policy.zip")
    try:
        check_regular(zip_path, BINARY_LIMIT, "policy.zip")
    except InputFileError as exc:
        raise PolicyFileError(str(exc)) from None
    problem = manifest_problem(meta, meta_path, ["policy.zip"], target=folder)
    if problem:
        raise PolicyFileError(problem)
    from stable_baselines3 import DDPG, DQN, SAC

    try:
        model = {"ddpg": DDPG, "dqn": DQN, "sac": SAC}[algorithm].load(zip_path, device="cpu")
    except Exception as exc:  # a damaged zip surfaces as many exception types inside SB3/torch
        raise PolicyFileError(f"{zip_path}: cannot load it as an SB3 {algorithm.upper()} model "
                              f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    expected = (3,)
    if tuple(model.observation_space.shape) != expected:
        raise PolicyFileError(f"{zip_path}: the model observes {model.observation_space.shape}, expected {expected}")
    return PolicyController(model, action, float(meta["p_max"]), meta.get("provenance", {}), float(meta["dt"]))
