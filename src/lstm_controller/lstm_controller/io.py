"""Model files: a folder with ``model.pt`` (the torch state dict) and ``model.json`` (the rest).

``model.json`` (schema ``lstm_inverse_model/1``)::

    {
      "schema": "lstm_inverse_model/1",
      "weights": "model.pt",                  # optional, relative to the JSON's folder
      "input_size": 2, "hidden_size": 32, "num_layers": 2,
      "inputs": ["theta_t [rad]", "theta_t+1 [rad]"], "output": "u_t [Pa]",   # informative
      "normalisation": {"input_mean": [m0, m1], "input_std": [s0, s1],
                        "output_mean": mu, "output_std": su},
      "dt": 0.05,                             # control period the model was trained at [s]
      "p_max": 10000.0,                       # pressure range of the training data [Pa]
      "provenance": {"algorithm": ..., "seed": ..., "samples": ..., "epochs": ...,
                     "date": ..., "data": ..., "validation_loss": ..., "config": {...}, ...}
    }

``model.pt`` holds exactly the state dict of ``InverseModel(hidden_size, num_layers)``:
``lstm.weight_ih_l{k}``, ``lstm.weight_hh_l{k}``, ``lstm.bias_ih_l{k}``, ``lstm.bias_hh_l{k}``
for each layer k, ``head.weight`` and ``head.bias``; it is read with
``torch.load(..., weights_only=True)``. Every problem with either file raises
``ModelFileError`` (a ``ValueError``) with one line naming the file and the problem.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import torch

from finger_common.checksum import manifest_problem, signed
from finger_common.files import BINARY_LIMIT, InputFileError, check_regular, read_bytes

from .model import InverseModel

SCHEMA = "lstm_inverse_model/1"
WEIGHTS = "model.pt"
METADATA = "model.json"
REQUIRED = ("schema", "input_size", "hidden_size", "num_layers", "normalisation", "dt", "p_max", "provenance")
NORMALISATION = ("input_mean", "input_std", "output_mean", "output_std")


class ModelFileError(ValueError):
    """A model file that cannot be used; the message is one line naming the file."""


def _one_line(text) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= 400 else s[:397] + "..."


def _fail(path: Path, problem: str) -> ModelFileError:
    return ModelFileError(f"LSTM model file {str(path)!r}: {_one_line(problem)}")


def _finite_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _positive_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x > 0


# ----------------------------------------------------------------------------- save

def _atomic_write(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600; a model file is for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def metadata_of(model: InverseModel, provenance: dict | None = None, dt: float | None = None,
                p_max: float | None = None) -> dict:
    meta = model.metadata
    return {
        "schema": SCHEMA,
        "weights": WEIGHTS,
        "input_size": model.input_size,
        "hidden_size": model.hidden_size,
        "num_layers": model.num_layers,
        "inputs": ["theta_t [rad]", "theta_t+1 [rad]"],
        "output": "u_t [Pa], the pressure applied from t to t+1",
        "normalisation": model.normalisation(),
        "dt": float(dt if dt is not None else meta.get("dt", 0.05)),
        "p_max": float(p_max if p_max is not None else meta.get("p_max", 10e3)),
        "provenance": dict(provenance if provenance is not None else meta.get("provenance", {})),
    }


def save_model(model: InverseModel, folder, provenance: dict | None = None, dt: float | None = None,
               p_max: float | None = None) -> Path:
    """Write ``folder/model.pt`` and ``folder/model.json`` (the folder is created); returns the folder.
    ``provenance``, ``dt`` and ``p_max`` default to those in ``model.metadata``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    meta = metadata_of(model, provenance, dt, p_max)
    json.dumps(meta, allow_nan=False)  # refuses NaN before anything is written
    state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    _atomic_write(folder / WEIGHTS, lambda f: torch.save(state, f))
    meta = signed(meta, folder, [WEIGHTS], roundtrip=lambda d: json.loads(json.dumps(d)))
    text = json.dumps(meta, indent=2, allow_nan=False) + "\n"
    _atomic_write(folder / METADATA, lambda f: f.write(text.encode()))
    model.metadata = {k: meta[k] for k in ("dt", "p_max", "provenance")} | {"path": str(folder)}
    return folder


# ----------------------------------------------------------------------------- load

def _resolve(path) -> tuple[Path, Path | None]:
    """(json path, explicit weights path or None) for a folder, a .json or a .pt."""
    p = Path(path)
    if p.is_dir():
        return p / METADATA, None
    if p.suffix == ".pt":
        return p.with_name(METADATA), p
    return p, None


def _read_metadata(path: Path) -> dict:
    if path.is_dir():
        raise _fail(path, "is a directory, expected the model's JSON file")
    if not path.exists():
        raise _fail(path, "file not found")
    try:
        raw = read_bytes(path, what="model's JSON file")
    except InputFileError as e:
        raise _fail(path, str(e).removeprefix(f"{path}: ")) from None
    try:
        meta = json.loads(raw.decode("utf-8"), parse_constant=lambda c: float(c))
    except UnicodeDecodeError as e:
        raise _fail(path, f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise _fail(path, f"invalid JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    if not isinstance(meta, dict):
        raise _fail(path, f"expected a JSON object, got {type(meta).__name__}")
    if "schema" not in meta:
        raise _fail(path, f"no 'schema' key (expected {SCHEMA!r})")
    if meta["schema"] != SCHEMA:
        raise _fail(path, f"schema {meta['schema']!r} is not {SCHEMA!r}")
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise _fail(path, f"missing key(s) {', '.join(missing)}")
    for k in ("input_size", "hidden_size", "num_layers"):
        if not _positive_int(meta[k]):
            raise _fail(path, f"'{k}' must be a positive integer, got {meta[k]!r}")
    if meta["input_size"] != 2:
        raise _fail(path, f"'input_size' must be 2 (θ_t, θ_t+1), got {meta['input_size']}")
    for k in ("dt", "p_max"):
        if not _finite_number(meta[k]) or meta[k] <= 0:
            raise _fail(path, f"'{k}' must be a finite number > 0, got {meta[k]!r}")
    if not isinstance(meta["provenance"], dict):
        raise _fail(path, f"'provenance' must be an object, got {type(meta['provenance']).__name__}")
    norm = meta["normalisation"]
    if not isinstance(norm, dict):
        raise _fail(path, f"'normalisation' must be an object, got {type(norm).__name__}")
    missing = [k for k in NORMALISATION if k not in norm]
    if missing:
        raise _fail(path, f"missing key(s) normalisation.{', normalisation.'.join(missing)}")
    n = meta["input_size"]
    for k in ("input_mean", "input_std"):
        v = norm[k]
        if not isinstance(v, list) or len(v) != n:
            raise _fail(path, f"normalisation.{k} must be a list of {n} numbers, got {v!r}")
        if not all(_finite_number(x) for x in v):
            raise _fail(path, f"normalisation.{k} must be finite numbers, got {v!r}")
    for k in ("output_mean", "output_std"):
        if not _finite_number(norm[k]):
            raise _fail(path, f"normalisation.{k} must be a finite number, got {norm[k]!r}")
    if not all(x > 0 for x in norm["input_std"]) or norm["output_std"] <= 0:
        raise _fail(path, "normalisation: standard deviations must be > 0")
    weights = meta.get("weights", WEIGHTS)
    if not isinstance(weights, str) or not weights:
        raise _fail(path, f"'weights' must be a file name, got {weights!r}")
    return meta


def _check_weights_file(path: Path) -> None:
    """A regular file under the size limit (checked before anything reads it: /dev/zero hangs a reader)."""
    if not path.exists():
        raise _fail(path, "file not found")
    try:
        check_regular(path, BINARY_LIMIT, "model weights file")
    except InputFileError as e:
        raise _fail(path, str(e).removeprefix(f"{path}: ")) from None


def _read_weights(path: Path) -> dict:
    _check_weights_file(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # zip/pickle/EOF/Runtime errors of a truncated or foreign file
        first = _one_line(e).split(". ")[0].rstrip(".")[:120]
        raise _fail(path, f"not a readable torch state dict, truncated or not a torch file "
                          f"({type(e).__name__}: {first})") from None
    if not isinstance(state, dict):
        raise _fail(path, f"expected a state dict of named tensors, got {type(state).__name__}")
    for k, v in state.items():
        if not isinstance(k, str) or not isinstance(v, torch.Tensor):
            raise _fail(path, f"expected a state dict of named tensors, entry {k!r} is {type(v).__name__}")
    return state


def load_model(path) -> InverseModel:
    """Load a model folder (or its ``model.json``, or its ``model.pt``); ``model.metadata`` gets
    dt, p_max, provenance and the path. Raises ``ModelFileError`` (one line) for any bad input."""
    json_path, weights_path = _resolve(path)
    meta = _read_metadata(json_path)
    if weights_path is None:
        weights_path = json_path.parent / meta.get("weights", WEIGHTS)
    _check_weights_file(weights_path)
    problem = manifest_problem(meta, json_path, [weights_path.name], target=json_path.parent)
    if problem:
        where, why = problem.split(": ", 1)
        raise _fail(Path(where), why)
    state = _read_weights(weights_path)
    norm = meta["normalisation"]
    model = InverseModel(meta["hidden_size"], meta["num_layers"], meta["input_size"],
                         norm["input_mean"], norm["input_std"], norm["output_mean"], norm["output_std"])
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise _fail(weights_path, f"tensors do not match the metadata ({meta['num_layers']} layers of "
                                  f"{meta['hidden_size']} in {json_path.name}): missing {missing or 'none'}, "
                                  f"unexpected {unexpected or 'none'}")
    for k, ref in expected.items():
        t = state[k]
        if tuple(t.shape) != tuple(ref.shape):
            raise _fail(weights_path, f"tensor {k!r} has shape {tuple(t.shape)}, the metadata in "
                                      f"{json_path.name} ({meta['num_layers']} layers of {meta['hidden_size']}) "
                                      f"needs {tuple(ref.shape)}")
        if not t.is_floating_point():
            raise _fail(weights_path, f"tensor {k!r} has dtype {t.dtype}, expected floating point")
        if not bool(torch.isfinite(t).all()):
            raise _fail(weights_path, f"tensor {k!r} has NaN or infinite values")
    model.load_state_dict({k: v.to(torch.float32) for k, v in state.items()})
    model.metadata = {"dt": float(meta["dt"]), "p_max": float(meta["p_max"]), "provenance": meta["provenance"],
                      "path": str(json_path.parent)}
    return model.eval()


def load_controller(path, mode: str = "closed_loop", p_max: float | None = None):
    """``LstmController(load_model(path), mode, p_max)``."""
    from .model import LstmController
    return LstmController(load_model(path), mode, p_max)
