"""FMC weights files: a small YAML (or JSON) document with a schema version and provenance.

    schema: fmc_weights/1
    memory_units: 4            # k: stored past errors; the current error is one more tap
    weights: [w0, w1, ..., wk] # [Pa/rad] before the activation, w0 on the current error
    bias: 0.0
    activation: tanh           # tanh (DDPG) | sigmoid (DQN) | linear (SAC, PI)
    scale: 500.0               # [Pa] increment for a unit activation output
    offset: 0.0                # [Pa] added to the increment (centres a sigmoid: -scale/2)
    dt: 0.05                   # [s] control period the weights were made for
    p_max: 10000.0             # [Pa]
    provenance: {algorithm: ..., seed: ..., training_samples: ..., episodes: ..., date: ..., config: ...}
    manifest: {content: <sha256>, files: {}}   # written on save; `finger sign FILE` after a hand edit

A DQN's FMC (``DiscreteFiniteMemoryController``) has ``activation: argmax``, ``weights`` as one
row per increment, ``bias`` one number per increment, and ``increments: [f_0, ..., f_m]`` [Pa] (no
scale, no offset). With a sigmoid hidden layer, ``hidden_weights`` (one row of memory_units + 1
numbers [1/rad] per unit) and ``hidden_bias`` (one per unit), and each ``weights`` row has one
number per hidden unit; without one, each row has memory_units + 1 numbers.

Every problem with a file is one line naming the file and the field: WeightsFileError. A file
whose content differs from its manifest (edited by hand) is refused until it is signed again on
purpose (``finger sign FILE``); so are weights whose output overflows for an admissible error.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import yaml

from finger_common.checksum import MANIFEST, manifest_problem, signed
from finger_common.files import InputFileError, read_text
from finger_common.lockstep import ANGLE_LIMIT

from .fmc import ACTIVATIONS, DiscreteFiniteMemoryController, FiniteMemoryController, is_finite_number

SCHEMA = "fmc_weights/1"
REQUIRED = ("schema", "memory_units", "weights", "activation", "dt", "p_max", "provenance")
OPTIONAL = {"bias": 0.0, "scale": 1.0, "offset": 0.0}
#: [rad] the largest error a file must answer with a finite pressure: between two angles the
#: controller node admits (lockstep.ANGLE_LIMIT each)
ADMISSIBLE_ERROR = 2 * ANGLE_LIMIT
DISCRETE_ONLY = ("increments", "hidden_weights", "hidden_bias")
DRIFT_LIMIT = 1e-9
"""A continuous FMC's increment at zero error, relative to its scale, above which it is refused: an
increment law with a constant term ramps the pressure (rounding of a sigmoid's offset stays below)."""


class WeightsFileError(ValueError):
    """A weights file that cannot be used; the message names the file and the problem."""


def load_weights(path) -> tuple[FiniteMemoryController, dict]:
    """(controller, the file's plain data); WeightsFileError (one line) for any bad file."""
    path = Path(path)
    controller, data = _parse(path)
    problem = overflow(controller) or manifest_problem(data, path)
    if problem:
        raise WeightsFileError(problem if problem.startswith(str(path)) else f"{path}: {problem}")
    return controller, data


def overflow(controller) -> str | None:
    """Why ``controller``'s pressure is not finite for some error of at most ADMISSIBLE_ERROR on every
    tap, or None: bounds of every sum it forms, each term taken positive (no cancellation to hide an
    overflow, as 1e308 - 1e308 does)."""
    e = ADMISSIBLE_ERROR

    def bound(rows, bias, x) -> float:
        return max(math.fsum(abs(w) * x for w in row) + abs(b) for row, b in zip(rows, bias))

    if controller.activation == "argmax":
        sums = [("weights", controller.weights, controller.bias, e)]
        if controller.hidden_weights:
            sums = [("hidden_weights", controller.hidden_weights, controller.hidden_bias, e),
                    ("weights", controller.weights, controller.bias, 1.0)]
    else:
        sums = [("weights", [controller.weights], [controller.bias], e)]
    for name, rows, bias, x in sums:
        try:
            largest = bound(rows, bias, x)
        except OverflowError:
            largest = math.inf
        if not math.isfinite(largest):
            return (f"{name} overflow: for an error of {e:.2f} rad on every tap their sum is not a finite number "
                    f"(the pressure would be NaN): refused")
    if controller.activation != "argmax":
        z = largest if controller.activation == "linear" else 1.0
        if not math.isfinite(abs(controller.scale) * z + abs(controller.offset)):
            return (f"scale overflow: for an error of {e:.2f} rad on every tap the increment scale * act(z) + "
                    f"offset is not a finite number: refused")
    return None


def _parse(path: Path) -> tuple[FiniteMemoryController, dict]:
    where = str(path)
    try:
        text = read_text(path, what="weights file")
    except InputFileError as exc:
        raise WeightsFileError(str(exc)) from None
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise WeightsFileError(f"{where}: not valid {'JSON' if path.suffix == '.json' else 'YAML'} "
                               f"(truncated?): {first}") from None
    if not isinstance(data, dict):
        raise WeightsFileError(f"{where}: expected a mapping with the keys {', '.join(REQUIRED)}")
    if data.get("schema") != SCHEMA:
        raise WeightsFileError(f"{where}: schema is {data.get('schema')!r}, this version reads {SCHEMA!r}")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise WeightsFileError(f"{where}: missing {', '.join(missing)}")
    unknown = sorted(set(data) - set(REQUIRED) - set(OPTIONAL) - set(DISCRETE_ONLY) - {MANIFEST})
    if unknown:
        raise WeightsFileError(f"{where}: unknown keys {', '.join(unknown)}")
    k = data["memory_units"]
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise WeightsFileError(f"{where}: memory_units must be an integer >= 0, got {k!r}")
    if data["activation"] == "argmax":
        return _load_discrete(where, data, k), data
    extra = [key for key in DISCRETE_ONLY if key in data]
    if extra:
        raise WeightsFileError(f"{where}: {', '.join(extra)} belong to activation argmax (a DQN's FMC), "
                               f"not {data['activation']!r}")
    w = data["weights"]
    if not isinstance(w, list) or len(w) != k + 1:
        raise WeightsFileError(f"{where}: weights must be a list of memory_units + 1 = {k + 1} numbers "
                               f"(the current error and {k} stored ones), got "
                               f"{len(w) if isinstance(w, list) else type(w).__name__}")
    numbers = {f"weights[{i}]": v for i, v in enumerate(w)}
    numbers.update({key: data.get(key, default) for key, default in OPTIONAL.items()})
    numbers.update(dt=data["dt"], p_max=data["p_max"])
    for name, v in numbers.items():
        _finite(where, name, v)
    if data["activation"] not in ACTIVATIONS:
        raise WeightsFileError(f"{where}: activation must be one of {', '.join(sorted(ACTIVATIONS) + ['argmax'])}, "
                               f"got {data['activation']!r}")
    _check_plant_and_provenance(where, data)
    c = FiniteMemoryController(tuple(float(x) for x in w), float(data.get("bias", 0.0)), data["activation"],
                               float(data.get("scale", 1.0)), float(data["p_max"]),
                               provenance=data["provenance"], offset=float(data.get("offset", 0.0)))
    drift = c.scale * ACTIVATIONS[c.activation](c.bias) + c.offset
    if abs(drift) > DRIFT_LIMIT * max(abs(c.scale), 1.0):
        raise WeightsFileError(
            f"{where}: bias {c.bias:g} (with offset {c.offset:g}) makes the increment at zero error {drift:.3g} Pa "
            f"per step, a constant ramp of the pressure (a steady error of {_steady_error_deg(c, drift):.3g} deg); "
            f"the paper's FMC is a weighted sum of errors: set bias to 0 (or offset to -scale * act(bias)) and "
            f"accept the edit with `finger sign {where}`, or retrain")
    return c, data


def _steady_error_deg(c, drift: float) -> float:
    """|e| at which the taps cancel the drift (linearised activation): -drift / (scale act'(b) sum w)."""
    h = 1e-6
    slope = c.scale * (ACTIVATIONS[c.activation](c.bias + h) - ACTIVATIONS[c.activation](c.bias - h)) / (2 * h)
    total = math.fsum(c.weights) * slope
    return math.degrees(abs(drift / total)) if total else math.inf


def _finite(where: str, name: str, v) -> float:
    if not is_finite_number(v):
        raise WeightsFileError(f"{where}: {name} must be a finite number, got {v!r}")
    return float(v)


def _check_plant_and_provenance(where: str, data: dict) -> None:
    """What both kinds of weights file carry: the dt and p_max they were made for, and how."""
    if not data["dt"] > 0 or not data["p_max"] > 0:
        raise WeightsFileError(f"{where}: dt and p_max must be > 0")
    if not isinstance(data["provenance"], dict):
        raise WeightsFileError(f"{where}: provenance must be a mapping (how the weights were made)")


def _load_discrete(where: str, data: dict, k: int) -> DiscreteFiniteMemoryController:
    extra = sorted(set(data) & {"scale", "offset"})
    if extra:
        raise WeightsFileError(f"{where}: {', '.join(extra)} do not apply to activation argmax")
    f = data.get("increments")
    if not isinstance(f, list) or len(f) < 2:
        raise WeightsFileError(f"{where}: activation argmax needs increments: a list of at least 2 "
                               f"pressure increments [Pa]")
    increments = tuple(_finite(where, f"increments[{j}]", v) for j, v in enumerate(f))
    hidden, hidden_bias = _hidden_layer(where, data, k)
    width = len(hidden) if hidden else k + 1
    what = f"{width} numbers (one per hidden unit)" if hidden else f"memory_units + 1 = {k + 1} numbers"
    rows, bias = data["weights"], data.get("bias")
    if not isinstance(rows, list) or len(rows) != len(f):
        raise WeightsFileError(f"{where}: weights must hold one row per increment ({len(f)} rows)")
    weights = []
    for j, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != width:
            raise WeightsFileError(f"{where}: weights[{j}] must be a list of {what}")
        weights.append(tuple(_finite(where, f"weights[{j}][{i}]", v) for i, v in enumerate(row)))
    if not isinstance(bias, list) or len(bias) != len(f):
        raise WeightsFileError(f"{where}: bias must be a list of one number per increment ({len(f)})")
    bias = tuple(_finite(where, f"bias[{j}]", v) for j, v in enumerate(bias))
    _finite(where, "dt", data["dt"])
    p_max = _finite(where, "p_max", data["p_max"])
    _check_plant_and_provenance(where, data)
    return DiscreteFiniteMemoryController(tuple(weights), bias, increments, p_max, provenance=data["provenance"],
                                          hidden_weights=hidden, hidden_bias=hidden_bias)


def _hidden_layer(where: str, data: dict, k: int) -> tuple[tuple, tuple]:
    """(V, c) of the sigmoid hidden layer, or ((), ()) if the file has none."""
    if "hidden_weights" not in data and "hidden_bias" not in data:
        return (), ()
    rows, bias = data.get("hidden_weights"), data.get("hidden_bias")
    if not isinstance(rows, list) or not rows:
        raise WeightsFileError(f"{where}: hidden_weights must be a list of rows, one per hidden unit")
    hidden = []
    for j, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != k + 1:
            raise WeightsFileError(f"{where}: hidden_weights[{j}] must be a list of memory_units + 1 = {k + 1} numbers")
        hidden.append(tuple(_finite(where, f"hidden_weights[{j}][{i}]", v) for i, v in enumerate(row)))
    if not isinstance(bias, list) or len(bias) != len(rows):
        raise WeightsFileError(f"{where}: hidden_bias must be a list of one number per hidden unit ({len(rows)})")
    return tuple(hidden), tuple(_finite(where, f"hidden_bias[{j}]", v) for j, v in enumerate(bias))


def implausible(controller) -> list[str]:
    """Warnings about weights no plant can use well: increments beyond p_max in one step (every
    error then saturates the pressure: bang-bang), or a controller that cannot move the pressure
    at all, or not down. Warnings, not errors: such a file may be an experiment on purpose."""
    p_max, out = controller.p_max, []
    if controller.activation == "argmax":
        f = controller.increments
        if max(abs(x) for x in f) > p_max:
            out.append(f"increments up to {max(abs(x) for x in f):g} Pa a step exceed p_max {p_max:g} Pa: "
                       "the pressure jumps to a limit (bang-bang)")
        if min(f) >= 0 or max(f) <= 0:
            out.append(f"every increment is {'>= 0' if min(f) >= 0 else '<= 0'}: the pressure can only go "
                       f"{'up' if min(f) >= 0 else 'down'}")
        return out
    w, scale, offset = controller.weights, controller.scale, controller.offset
    if controller.activation == "linear":
        per_degree = abs(scale * sum(w)) * math.pi / 180.0
        if per_degree > p_max:
            out.append(f"a steady 1 deg error moves the pressure by {per_degree:g} Pa a step, more than p_max "
                       f"{p_max:g} Pa: the pressure jumps to a limit (bang-bang)")
    else:
        low, high = (-1.0, 1.0) if controller.activation == "tanh" else (0.0, 1.0)
        largest = max(abs(scale * low + offset), abs(scale * high + offset))
        if largest > p_max:
            out.append(f"increments up to {largest:g} Pa a step (scale {scale:g}, offset {offset:g}) exceed p_max "
                       f"{p_max:g} Pa: the pressure jumps to a limit (bang-bang)")
    if scale == 0 or not any(w):
        out.append("every weight (or the scale) is 0: the pressure never follows the error")
    return out


def save_weights(path, controller, dt: float, provenance: dict) -> Path:
    path = Path(path)
    if isinstance(controller, DiscreteFiniteMemoryController):
        data = dict(schema=SCHEMA, memory_units=controller.memory_units,
                    weights=[[float(x) for x in row] for row in controller.weights],
                    bias=[float(x) for x in controller.bias], activation="argmax",
                    increments=[float(x) for x in controller.increments], dt=float(dt),
                    p_max=float(controller.p_max), provenance=provenance)
        if controller.hidden_weights:
            data.update(hidden_weights=[[float(x) for x in row] for row in controller.hidden_weights],
                        hidden_bias=[float(x) for x in controller.hidden_bias])
        return _write(path, data)
    data = dict(schema=SCHEMA, memory_units=controller.memory_units, weights=[float(x) for x in controller.weights],
                bias=float(controller.bias), activation=controller.activation, scale=float(controller.scale),
                offset=float(controller.offset), dt=float(dt), p_max=float(controller.p_max), provenance=provenance)
    return _write(path, data)


def write_weights_data(path, data: dict) -> Path:
    """Write a weights file's data with its manifest (signed over what a reader will parse)."""
    return _write(Path(path), data)


def _write(path: Path, data: dict) -> Path:
    """Signed, written to a temporary file first and renamed: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        data = signed(data, path.parent, roundtrip=lambda d: json.loads(json.dumps(d)))
        text = json.dumps(data, indent=2) + "\n"
    else:
        data = signed(data, path.parent, roundtrip=lambda d: yaml.safe_load(yaml.safe_dump(d, sort_keys=False)))
        text = yaml.safe_dump(data, sort_keys=False)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path
