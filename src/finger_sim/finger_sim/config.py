"""Every physical and numerical setting of the finger, with its unit and range, in one place."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from finger_common.settings import field_docs

from .errors import ConfigError
from .geometry import FingerGeometry
from .materials import LAWS
from .stepping import TOLERANCE_RANGE


@dataclass(frozen=True)
class MaterialConfig:
    law: str = "neo_hookean"
    """'neo_hookean' (default; stays valid at large bending) or 'corotational'."""
    young: float = 0.55e6
    """Young's modulus of the silicone [Pa]."""
    poisson: float = 0.45
    """Poisson's ratio of the silicone."""
    density: float = 1070.0
    """[kg/m^3], both materials."""
    limiting_stiffness_ratio: float = 30.0
    """Young's modulus of the strain-limiting layer over the silicone's."""
    limiting_poisson: float = 0.3
    """Poisson's ratio of the strain-limiting layer."""


@dataclass(frozen=True)
class SolverConfig:
    dt: float = 0.05
    """Control period [s]: one call of step() advances by dt."""
    substeps: int = 2
    """Implicit steps of the scheme per control period when ``tolerance`` is 0; with error
    control, the substeps of the first period (later periods start from the last one's)."""
    tolerance: float = 1e-3
    """[rad] error-controlled stepping: the local error each substep may make in the tip angle
    (and in the rms displacement over the finger's length), from the scheme's embedded
    estimate (finger_sim.stepping); 0: ``substeps`` fixed substeps. 1e-3 keeps θ within 3.1 %
    of the time-converged plant 0.25 s after a step to p_max (two fixed substeps: -24 %)."""
    scheme: str = "sdirk2"
    """'sdirk2' (default; Alexander's two-stage SDIRK: second order, L-stable, two solves per
    substep) or 'euler' (backward Euler: first order, one Newton solve per substep)."""
    mode: str = "newton"
    """'newton' (iterate to tolerance) or 'linearized' (one linear solve per substep, as SOFA's EulerImplicit)."""
    newton_rtol: float = 1e-6
    """Residual norm over external force norm at convergence."""
    newton_atol: float = 1e-9
    """Residual norm [N] that counts as converged whatever the load."""
    newton_share: float = 0.01
    """With error control (``tolerance`` > 0), a stage's Newton also stops once its estimated
    distance to the solution, in the tip-angle measure of the error control, is below this share
    of ``tolerance`` (Hairer and Wanner, Solving ODEs II, IV.8) and its residual is within 100
    times ``newton_rtol``: iterating further refines what the time step's own error dwarfs.
    0: by the residual alone (``newton_rtol``, ``newton_atol``).
    The reduced model's; the full model stops by the residual."""
    max_iterations: int = 25
    """Newton iterations per substep before NewtonDivergenceError."""
    rayleigh_mass: float = 0.1
    """Rayleigh damping, mass coefficient alpha [1/s] (SOFA tutorial: 0.1)."""
    rayleigh_stiffness: float = 0.01
    """Rayleigh damping, stiffness coefficient beta [s], on the material tangent at the start of
    each substep. The SOFA tutorial uses 0.1; under pressure our plane-strain finger is about 40
    times softer than its material tangent, so 0.1 would give a 4 s step response (docs/simulator.md)."""


@dataclass(frozen=True)
class ContactConfig:
    enabled: bool = True
    """Frictionless self-contact of the outer walls (the facing walls of the slits): a smooth
    log barrier in the incremental potential. Without it the walls pass through each other from
    about 3.75 kPa on converged meshes (docs/simulator.md)."""
    activation_distance: float = 2e-5
    """Gap [m] below which the barrier acts (IPC's d-hat): the walls never come closer than
    0 and start to push at this gap, so they stop between 0 and d-hat apart where hard contact
    would close the gap. 0.02 mm, 1 % of the 2 mm slit (docs/simulator.md: the stand-off)."""
    stiffness: float = 0.1
    """The barrier's stiffness per unit wall length at half its range, over that of a layer of
    the silicone d-hat thick (E depth / d-hat) [-]: contact.per_length_stiffness. Mesh
    independent: the energy is an integral along the walls (contact.node_stiffness)."""
    search_radius: float = 4e-3
    """Node-segment pairs closer than this at rest [m] are the contact candidates."""


@dataclass(frozen=True)
class LimitsConfig:
    p_max: float = 10e3
    """Largest accepted chamber gauge pressure [Pa]; commands are clamped to [0, p_max]. 10 kPa
    bends the finger with wall contact to about 100 degrees, the range of the paper's finger."""
    max_rate: float = 0.0
    """Largest pressure change per second [Pa/s]; 0 disables the rate limit."""


@dataclass(frozen=True)
class FingerConfig:
    geometry: FingerGeometry = field(default_factory=FingerGeometry)
    mesh_nodes: int = 8000
    """Target node count of the mesh, mid-side nodes included (the mesher lands within 5 %).
    8 000 quadratic nodes put the static tip angle within 3 % of the converged one."""
    mesh_min_angle: float = 30.0
    """Smallest triangle angle [deg] the mesher guarantees."""
    mesh_order: int = 2
    """2: quadratic (6-node) triangles, which do not lock in the bending of the thin walls;
    1: linear (3-node) triangles (30-50 % too stiff on meshes that run fast)."""
    material: MaterialConfig = field(default_factory=MaterialConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    gravity: tuple[float, float] = (0.0, 0.0)
    """Body acceleration [m/s^2] in the section's plane; (0, -9.81) hangs the finger flat."""
    rom_file: str = "auto"
    """A reduced-order model (.npz from finger_rom) of this configuration's full model (same mesh,
    material, contact, damping and limits), run in its place: 'auto' takes the shipped one when
    one fits (the default finger's does, 20 times faster than its full model) and otherwise runs
    the full model; '' always runs the full finite-element model."""

    def __post_init__(self):
        _check(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> "FingerConfig":
        """Build from nested plain data (a YAML file); unknown or mistyped keys raise ConfigError naming them."""
        return _from_dict(cls, data or {}, "")

    @classmethod
    def from_params_file(cls, path) -> "FingerConfig":
        """The plant of a simulator node's ROS params file (``node: ros__parameters: ...``): its
        sections merged in order, the node-only settings (mode, max_steps, ...) left out."""
        import yaml

        from finger_common.files import InputFileError, read_text

        try:
            data = yaml.safe_load(read_text(path, what="params file"))
        except InputFileError as exc:
            raise ConfigError(str(exc)) from None
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read a params file: {' '.join(str(exc).split())}") from None
        fields = {f.name for f in dataclasses.fields(cls)}
        merged: dict[str, Any] = {}
        sections = []

        def walk(node) -> None:
            for key, value in node.items():
                if key == "ros__parameters" and isinstance(value, dict):
                    sections.append(key)
                    merged.update({k: v for k, v in value.items() if k in fields})
                elif isinstance(value, dict):
                    walk(value)

        if isinstance(data, dict):
            walk(data)
        if not sections:
            raise ConfigError(f"{path}: not a ROS params file (expected 'node_name: ros__parameters: ...')")
        try:
            return cls.from_dict(merged)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes) -> "FingerConfig":
        """Copy with dotted-path changes, e.g. replace(**{"solver.dt": 0.01})."""
        data = self.to_dict()
        for path, value in changes.items():
            node = data
            *parents, leaf = path.split(".")
            for p in parents:
                if not isinstance(node.get(p), dict):
                    raise ConfigError(f"unknown setting '{path}'")
                node = node[p]
            if leaf not in node:
                raise ConfigError(f"unknown setting '{path}'")
            node[leaf] = value
        return FingerConfig.from_dict(data)


def _from_dict(cls, data, prefix):
    if not isinstance(data, dict):
        raise ConfigError(f"setting '{prefix.rstrip('.')}' must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if key not in fields:
            raise ConfigError(f"unknown setting '{name}' (known: {', '.join(sorted(fields))})")
        default = fields[key].default
        if default is dataclasses.MISSING:
            default = fields[key].default_factory()
        if dataclasses.is_dataclass(default):
            kwargs[key] = _from_dict(type(default), value, name + ".")
        else:
            kwargs[key] = _coerce(name, value, default)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or 'finger'}: {exc}") from None


def _coerce(name, value, default):
    if isinstance(default, bool) or isinstance(default, str):
        if type(value) is not type(default):
            raise ConfigError(f"setting '{name}' must be a {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"setting '{name}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"setting '{name}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise ConfigError(f"setting '{name}' must be a list of {len(default)} numbers, got {value!r}")
        return tuple(_coerce(f"{name}[{i}]", v, d) for i, (v, d) in enumerate(zip(value, default)))
    return value


def _check(c: FingerConfig):
    def need(ok, name, value, what):
        if not ok:
            raise ConfigError(f"setting '{name}' = {value!r} is out of range: {what}")

    m, s, lim = c.material, c.solver, c.limits
    need(m.law in LAWS, "material.law", m.law, f"one of {sorted(LAWS)}")
    need(math.isfinite(m.young) and m.young > 0, "material.young", m.young, "> 0 Pa")
    need(-1.0 < m.poisson < 0.5, "material.poisson", m.poisson, "in (-1, 0.5)")
    need(-1.0 < m.limiting_poisson < 0.5, "material.limiting_poisson", m.limiting_poisson, "in (-1, 0.5)")
    need(math.isfinite(m.density) and m.density > 0, "material.density", m.density, "> 0 kg/m^3")
    need(math.isfinite(m.limiting_stiffness_ratio) and m.limiting_stiffness_ratio > 0,
         "material.limiting_stiffness_ratio", m.limiting_stiffness_ratio, "> 0")
    need(math.isfinite(s.dt) and 0 < s.dt <= 1.0, "solver.dt", s.dt, "in (0, 1] s")
    need(1 <= s.substeps <= 1000, "solver.substeps", s.substeps, "in [1, 1000]")
    need(s.tolerance == 0.0 or TOLERANCE_RANGE[0] <= s.tolerance <= TOLERANCE_RANGE[1], "solver.tolerance",
         s.tolerance, f"0 (fixed substeps) or in [{TOLERANCE_RANGE[0]:g}, {TOLERANCE_RANGE[1]:g}] rad")
    need(s.mode in ("newton", "linearized"), "solver.mode", s.mode, "'newton' or 'linearized'")
    need(s.scheme in SCHEMES, "solver.scheme", s.scheme, " or ".join(repr(k) for k in SCHEMES))
    need(c.mesh_order in (1, 2), "mesh_order", c.mesh_order, "1 (linear) or 2 (quadratic triangles)")
    k = c.contact
    need(math.isfinite(k.activation_distance) and 0 < k.activation_distance < 0.25 * c.geometry.slit_width,
         "contact.activation_distance", k.activation_distance, f"in (0, {0.25 * c.geometry.slit_width:g}) m (a quarter of the slit)")
    need(math.isfinite(k.stiffness) and k.stiffness > 0, "contact.stiffness", k.stiffness, "> 0")
    need(math.isfinite(k.search_radius) and k.search_radius >= 2 * k.activation_distance, "contact.search_radius",
         k.search_radius, f">= 2 * contact.activation_distance = {2 * k.activation_distance:g} m")
    need(0 < s.newton_rtol < 1, "solver.newton_rtol", s.newton_rtol, "in (0, 1)")
    need(s.newton_atol > 0, "solver.newton_atol", s.newton_atol, "> 0 N")
    need(math.isfinite(s.newton_share) and 0 <= s.newton_share <= 0.5, "solver.newton_share", s.newton_share,
         "in [0, 0.5] (0: by the residual alone)")
    need(1 <= s.max_iterations <= 1000, "solver.max_iterations", s.max_iterations, "in [1, 1000]")
    need(s.rayleigh_mass >= 0, "solver.rayleigh_mass", s.rayleigh_mass, ">= 0 1/s")
    need(s.rayleigh_stiffness >= 0, "solver.rayleigh_stiffness", s.rayleigh_stiffness, ">= 0 s")
    need(math.isfinite(lim.p_max) and lim.p_max > 0, "limits.p_max", lim.p_max, "> 0 Pa")
    need(math.isfinite(lim.max_rate) and lim.max_rate >= 0, "limits.max_rate", lim.max_rate, ">= 0 Pa/s (0: off)")
    need(50 <= c.mesh_nodes <= 200_000, "mesh_nodes", c.mesh_nodes, "in [50, 200000]")
    need(10.0 <= c.mesh_min_angle <= 33.0, "mesh_min_angle", c.mesh_min_angle, "in [10, 33] deg")
    need(all(math.isfinite(g) for g in c.gravity), "gravity", c.gravity, "finite")


#: bounds of the numeric settings, for interfaces that declare them (ROS parameter descriptors);
#: _check is the authority, these only mirror it
RANGES = {
    "mesh_nodes": (50, 200_000), "mesh_min_angle": (10.0, 33.0),
    "material.young": (1.0, 1e10), "material.poisson": (-0.99, 0.499), "material.density": (1.0, 1e5),
    "material.limiting_stiffness_ratio": (1e-3, 1e4), "material.limiting_poisson": (-0.99, 0.499),
    "solver.dt": (1e-5, 1.0), "solver.substeps": (1, 1000), "solver.tolerance": (0.0, TOLERANCE_RANGE[1]), "solver.newton_rtol": (1e-14, 0.1),
    "solver.newton_atol": (1e-15, 1.0), "solver.max_iterations": (1, 1000),
    "solver.rayleigh_mass": (0.0, 1e3), "solver.rayleigh_stiffness": (0.0, 10.0),
    "limits.p_max": (1.0, 1e7), "limits.max_rate": (0.0, 1e9), "mesh_order": (1, 2),
    "contact.activation_distance": (1e-7, 5e-4), "contact.stiffness": (1e-6, 1e6), "contact.search_radius": (1e-6, 0.1),
}
SCHEMES = ("sdirk2", "euler")
CHOICES = {"material.law": tuple(LAWS), "solver.mode": ("newton", "linearized"), "solver.scheme": SCHEMES}


def setting_table(config: FingerConfig | None = None) -> list[tuple[str, Any, str]]:
    """(dotted name, default value, description) of every setting, from the field docstrings."""
    config = config or FingerConfig()
    rows = []

    def walk(obj, prefix):
        docs = field_docs(type(obj))
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            else:
                rows.append((f"{prefix}{f.name}", value, docs.get(f.name, "")))

    walk(config, "")
    return rows


LINEAR = {"mesh_order": 1, "mesh_nodes": 500, "contact.enabled": False, "solver.scheme": "euler",
          "solver.substeps": 1, "solver.tolerance": 0.0, "limits.p_max": 25e3, "rom_file": ""}
"""The linear model's settings over the default's (dotted names: FingerConfig.replace, a
simulator node's parameters, `--set`)."""
PLANTS = ("physical", "linear")
"""The named plants: the default (physical) finger and linear_finger()."""


def linear_finger(**changes) -> FingerConfig:
    """The earlier default plant: linear triangles on about 500 nodes, no wall contact, one
    backward-Euler step per period, p_max 25 kPa. About 800 steps/s, but 30-50 % too stiff, its
    transient twice too slow and its walls passing through each other (docs/simulator.md): for
    tests of the machinery and quick experiments, not for results about the finger."""
    return FingerConfig().replace(**{**LINEAR, **changes})


def plant_config(plant: str = "physical", **changes) -> FingerConfig:
    """The named plant's configuration, with dotted-path changes; ConfigError for an unknown name."""
    if plant not in PLANTS:
        raise ConfigError(f"plant {plant!r} is not one of {', '.join(PLANTS)}")
    return (linear_finger() if plant == "linear" else FingerConfig()).replace(**changes)
