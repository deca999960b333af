"""A run described in YAML: which nodes to start, with which parameters and remappings, and which one ends it.

```yaml
run:
  name: pi_default            # required: names the run's outputs (bag, report)
  namespace: /finger          # default /finger
  ends_with: finger_sim       # the node whose clean exit (code 0) ends the run; default: the first node
nodes:
  - name: finger_sim          # required, unique, [A-Za-z_][A-Za-z0-9_]*
    package: finger_sim       # required
    executable: finger_sim    # required
    parameters:               # params-file paths (relative to this file's folder) and/or inline mappings
      - config/finger_sim.yaml
      - {mode: lockstep, max_steps: 400}
    remappings: {pressure_cmd: pi/pressure_cmd}
    arguments: []             # extra argv before --ros-args
```

Parameters apply in the order listed (a later entry overrides an earlier one, as with repeated
``--params-file``). A params file must be in the ROS form (``node: ros__parameters: ...``) and have a
section that applies to the node's fully qualified name: with a namespace, a bare ``finger_sim:`` key
does *not* apply to ``/finger/finger_sim`` (ROS ignores it silently), so such a file is refused; use
``/**:`` or ``/finger/finger_sim:``.

Every error is a `RunSpecError` whose message is one line naming the file and the key path, e.g.
``run.yaml: nodes[2].parameters[0]: no such file config/x.yaml``. No rclpy here.
"""
from __future__ import annotations

import dataclasses
import difflib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Union

import yaml

from .files import InputFileError, read_text

__all__ = ["RunSpecError", "NodeSpec", "RunSpec", "ParamItem", "load_run_spec", "parse_run_spec",
           "node_fqn", "params_sections", "check_params_file"]

DEFAULT_NAMESPACE = "/finger"
NODE_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
RUN_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*\Z")   # safe as a file or folder name
NAMESPACE_RE = re.compile(r"/\Z|(/[A-Za-z_][A-Za-z0-9_]*)+\Z")
TOPIC_NAME_RE = re.compile(r"[A-Za-z0-9_~/{}]+\Z")           # loose: rcl validates names fully

TOP_KEYS = ("run", "nodes")
RUN_KEYS = ("name", "namespace", "ends_with")
NODE_KEYS = ("name", "package", "executable", "parameters", "remappings", "arguments")

ParamItem = Union[Path, dict]
"""One entry of a node's ``parameters``: an absolute params-file path, or a dict of inline parameters."""


class RunSpecError(ValueError):
    """A run description that cannot be used; the message is one line naming the file and the key path."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the run: one process."""

    name: str
    """Node name (``-r __node:=name``), unique within the run."""
    package: str
    executable: str
    parameters: tuple[ParamItem, ...] = ()
    """Params files (absolute paths) and inline parameter dicts, in the order they apply."""
    remappings: dict[str, str] = field(default_factory=dict)
    """``from -> to``, passed as ``-r from:=to``."""
    arguments: tuple[str, ...] = ()
    """Extra argv before ``--ros-args``."""


@dataclass(frozen=True)
class RunSpec:
    """A validated run description. Change it with the ``with_*`` methods, which return a new spec."""

    name: str
    namespace: str
    ends_with: str
    nodes: tuple[NodeSpec, ...]
    source: str = "run spec"
    """Where it came from (the YAML path as given); prefixes error messages."""

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise RunSpecError(f"{self.source}: no node named {name!r} (nodes: {', '.join(self.node_names)})")

    @property
    def node_names(self) -> list[str]:
        return [n.name for n in self.nodes]

    def fqn(self, node: str) -> str:
        """The fully qualified name the node will have, e.g. ``/finger/finger_sim``."""
        return node_fqn(self.namespace, self.node(node).name)

    def _replace_node(self, name: str, **changes) -> RunSpec:
        self.node(name)
        nodes = tuple(dataclasses.replace(n, **changes) if n.name == name else n for n in self.nodes)
        return dataclasses.replace(self, nodes=nodes)

    def with_remappings(self, node: str, remappings: Mapping[str, str], *, replace: bool = False) -> RunSpec:
        """A copy in which `node`'s remappings are updated with (or, with `replace`, replaced by) `remappings`."""
        where = f"{self.source}: override {node}.remappings"
        new = _remappings(dict(remappings), where)
        old = {} if replace else self.node(node).remappings
        return self._replace_node(node, remappings={**old, **new})

    def with_parameters(self, node: str, parameters: Mapping[str, Any]) -> RunSpec:
        """A copy in which `parameters` (an inline mapping) apply to `node` after all its others."""
        where = f"{self.source}: override {node}.parameters"
        params = _inline_params(parameters, where)
        return self._replace_node(node, parameters=self.node(node).parameters + (params,))

    def with_node(self, node: NodeSpec) -> RunSpec:
        """A copy with `node` added at the end, or in place of the node of the same name."""
        where = f"{self.source}: override node {node.name!r}"
        _node_name(node.name, where + ".name")
        for i, item in enumerate(node.parameters):
            if not isinstance(item, (Path, dict)):
                raise RunSpecError(f"{where}.parameters[{i}]: expected a Path or a mapping, got {_kind(item)}")
            if isinstance(item, Path):
                check_params_file(item, node_fqn(self.namespace, node.name), f"{where}.parameters[{i}]", str(item))
        if node.name in self.node_names:
            nodes = tuple(node if n.name == node.name else n for n in self.nodes)
        else:
            nodes = self.nodes + (node,)
        return dataclasses.replace(self, nodes=nodes)

    def without_nodes(self, *names: str) -> RunSpec:
        """A copy without the named nodes (e.g. to swap one controller for another)."""
        for name in names:
            self.node(name)
        if self.ends_with in names:
            raise RunSpecError(f"{self.source}: cannot remove {self.ends_with!r}: the run ends with it")
        return dataclasses.replace(self, nodes=tuple(n for n in self.nodes if n.name not in names))

    def with_overrides(self, *, name: str | None = None, namespace: str | None = None,
                       ends_with: str | None = None,
                       remappings: Mapping[str, Mapping[str, str]] | None = None,
                       parameters: Mapping[str, Mapping[str, Any]] | None = None) -> RunSpec:
        """Several changes at once: run fields, then per-node remappings and inline parameters (by node name)."""
        spec = self
        if name is not None:
            spec = dataclasses.replace(spec, name=_run_name(name, f"{self.source}: override run.name"))
        if namespace is not None:
            ns = _namespace(namespace, f"{self.source}: override run.namespace")
            spec = dataclasses.replace(spec, namespace=ns)
            spec._check_params_files(f"{self.source}: override run.namespace {ns}")
        if ends_with is not None:
            spec.node(ends_with)
            spec = dataclasses.replace(spec, ends_with=ends_with)
        for node, remaps in (remappings or {}).items():
            spec = spec.with_remappings(node, remaps)
        for node, params in (parameters or {}).items():
            spec = spec.with_parameters(node, params)
        return spec

    def _check_params_files(self, where: str) -> None:
        for n in self.nodes:
            for i, item in enumerate(n.parameters):
                if isinstance(item, Path):
                    check_params_file(item, node_fqn(self.namespace, n.name),
                                      f"{where}: {n.name}.parameters[{i}]", str(item))


# ----------------------------------------------------------------------------------------------- loading

class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping with the same key twice (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
                seen.add(key)
            except TypeError:      # unhashable key: let SafeLoader report it
                continue
            if dup:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
        return super().construct_mapping(node, deep)


def _read_yaml(path: Path, prefix: str) -> Any:
    """Parse a YAML file; errors become one-line `RunSpecError`s starting with `prefix`."""
    if path.is_dir():
        raise RunSpecError(f"{prefix}is a directory, not a file")
    if not path.exists():
        raise RunSpecError(f"{prefix}no such file")
    try:
        text = read_text(path, what="YAML file")  # a regular file under the limit: /dev/zero would hang
    except InputFileError as e:
        raise RunSpecError(f"{prefix}{str(e).removeprefix(f'{path}: ')}") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = " ".join(str(x) for x in (e.context, e.problem) if x) or "invalid YAML"
        raise RunSpecError(f"{prefix}{at}YAML error: {what}") from None
    except yaml.YAMLError as e:
        raise RunSpecError(f"{prefix}YAML error: {' '.join(str(e).split())}") from None


def load_run_spec(path: str | Path) -> RunSpec:
    """Read and validate a run description; relative params-file paths resolve against its folder."""
    path = Path(path)
    data = _read_yaml(path, f"{path}: ")
    return parse_run_spec(data, path.resolve().parent, source=str(path))


def parse_run_spec(data: Any, base_dir: str | Path, source: str = "run spec") -> RunSpec:
    """Validate an already-parsed run description (`source` names it in error messages)."""
    base_dir = Path(base_dir)
    p = f"{source}: "
    if not isinstance(data, dict):
        raise RunSpecError(f"{p}expected a mapping with keys 'run' and 'nodes', got {_kind(data)}")
    _known_keys(data, TOP_KEYS, p, "top level")
    run = _required(data, "run", source, "")
    if not isinstance(run, dict):
        raise RunSpecError(f"{p}run: expected a mapping, got {_kind(run)}")
    _known_keys(run, RUN_KEYS, p + "run: ", "run")
    name = _run_name(_required(run, "name", source, "run"), f"{p}run.name")
    namespace = _namespace(run.get("namespace", DEFAULT_NAMESPACE), f"{p}run.namespace")

    raw_nodes = _required(data, "nodes", source, "")
    if not isinstance(raw_nodes, list):
        raise RunSpecError(f"{p}nodes: expected a list of nodes, got {_kind(raw_nodes)}")
    if not raw_nodes:
        raise RunSpecError(f"{p}nodes: the run has no nodes")
    nodes: list[NodeSpec] = []
    first_index: dict[str, int] = {}
    for i, raw in enumerate(raw_nodes):
        node = _parse_node(raw, f"nodes[{i}]", source, base_dir, namespace)
        if node.name in first_index:
            raise RunSpecError(f"{p}nodes[{i}].name: duplicate node name {node.name!r} "
                               f"(also nodes[{first_index[node.name]}])")
        first_index[node.name] = i
        nodes.append(node)

    ends_with = run.get("ends_with", nodes[0].name)
    if not isinstance(ends_with, str):
        raise RunSpecError(f"{p}run.ends_with: expected a node name, got {_kind(ends_with)}")
    if ends_with not in first_index:
        raise RunSpecError(f"{p}run.ends_with: no node named {ends_with!r} (nodes: {', '.join(first_index)})")
    return RunSpec(name=name, namespace=namespace, ends_with=ends_with, nodes=tuple(nodes), source=source)


def _parse_node(raw: Any, key: str, source: str, base_dir: Path, namespace: str) -> NodeSpec:
    p = f"{source}: "
    if not isinstance(raw, dict):
        raise RunSpecError(f"{p}{key}: expected a mapping with name, package and executable, got {_kind(raw)}")
    _known_keys(raw, NODE_KEYS, f"{p}{key}: ", "node")
    name = _node_name(_required(raw, "name", source, key), f"{p}{key}.name")
    package = _nonempty_str(_required(raw, "package", source, key), f"{p}{key}.package")
    executable = _nonempty_str(_required(raw, "executable", source, key), f"{p}{key}.executable")

    params_raw = raw.get("parameters", [])
    if params_raw is None:
        params_raw = []
    if not isinstance(params_raw, list):
        raise RunSpecError(f"{p}{key}.parameters: expected a list of params-file paths and mappings, "
                           f"got {_kind(params_raw)}")
    params: list[ParamItem] = []
    fqn = node_fqn(namespace, name)
    for j, item in enumerate(params_raw):
        where = f"{p}{key}.parameters[{j}]"
        if isinstance(item, str):
            path = (base_dir / item).resolve()
            check_params_file(path, fqn, where, item)
            params.append(path)
        elif isinstance(item, dict):
            params.append(_inline_params(item, where))
        else:
            raise RunSpecError(f"{where}: expected a params-file path or a mapping of parameters, got {_kind(item)}")

    remaps = raw.get("remappings", {})
    remaps = _remappings({} if remaps is None else remaps, f"{p}{key}.remappings")

    args_raw = raw.get("arguments", [])
    if args_raw is None:
        args_raw = []
    if not isinstance(args_raw, list):
        raise RunSpecError(f"{p}{key}.arguments: expected a list of strings, got {_kind(args_raw)}")
    args = []
    for j, a in enumerate(args_raw):
        if isinstance(a, bool) or not isinstance(a, (str, int, float)):
            raise RunSpecError(f"{p}{key}.arguments[{j}]: expected a string, got {_kind(a)}")
        args.append(str(a))
    if "--ros-args" in args:
        raise RunSpecError(f"{p}{key}.arguments: must not contain --ros-args "
                           f"(use parameters and remappings; the launcher adds the ROS arguments)")
    return NodeSpec(name=name, package=package, executable=executable, parameters=tuple(params),
                    remappings=remaps, arguments=tuple(args))


# ------------------------------------------------------------------------------------------ params files

def node_fqn(namespace: str, name: str) -> str:
    return f"/{name}" if namespace == "/" else f"{namespace}/{name}"


def params_sections(data: Mapping) -> list[str]:
    """The node-name patterns of a ROS params mapping, as rcl reads them (nested keys join as namespaces)."""
    out: list[str] = []

    def walk(d: Mapping, prefix: str) -> None:
        for k, v in d.items():
            if k == "ros__parameters":
                out.append(prefix if prefix.startswith("/") else "/" + prefix)
            elif isinstance(v, dict):
                walk(v, f"{prefix}/{k}".replace("//", "/") if prefix else str(k))

    walk(data, "")
    return out


def _pattern_matches(pattern: str, fqn: str) -> bool:
    """rcl's node-name wildcards: ``/**`` is any number of tokens, ``*`` one token."""
    rx = re.escape(pattern).replace(r"/\*\*", r"(?:/[^/]+)*").replace(r"\*", r"[^/]+")
    return re.fullmatch(rx, fqn) is not None


def check_params_file(path: Path, fqn: str, where: str, shown: str) -> None:
    """Refuse a params file that is missing, not YAML, not the ROS form, or that has no section for `fqn`.

    `where` is the error prefix (file and key path), `shown` the path as the user wrote it.
    """
    if not path.exists():
        raise RunSpecError(f"{where}: no such file {shown}")
    data = _read_yaml(path, f"{where}: {shown}: ")
    if not isinstance(data, dict):
        raise RunSpecError(f"{where}: {shown}: expected a YAML mapping (node: ros__parameters: ...), "
                           f"got {_kind(data)}")
    sections = params_sections(data)
    if not sections:
        raise RunSpecError(f"{where}: {shown}: not a ROS params file: no 'ros__parameters' "
                           f"(expected the form 'node_name: ros__parameters: ...')")
    if not any(_pattern_matches(s, fqn) for s in sections):
        raise RunSpecError(f"{where}: {shown}: no section applies to node {fqn} (sections: {', '.join(sections)}); "
                           f"ROS would ignore the file: use '/**:' or '{fqn}:'")


# ---------------------------------------------------------------------------------------------- checks

def _kind(x: Any) -> str:
    if x is None:
        return "nothing (null)"
    if isinstance(x, dict):
        return "a mapping"
    if isinstance(x, list):
        return "a list"
    return f"{type(x).__name__} {x!r}"


def _known_keys(d: dict, allowed: Iterable[str], prefix: str, what: str) -> None:
    allowed = tuple(allowed)
    for k in d:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), allowed, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise RunSpecError(f"{prefix}unknown {what} key {k!r} (allowed: {', '.join(allowed)}){hint}")


def _required(d: dict, key: str, source: str, parent: str) -> Any:
    if key not in d:
        path = f"{parent}.{key}" if parent else key
        raise RunSpecError(f"{source}: {path}: missing required key")
    return d[key]


def _nonempty_str(x: Any, where: str) -> str:
    if not isinstance(x, str) or not x.strip():
        raise RunSpecError(f"{where}: expected a non-empty string, got {_kind(x)}")
    return x


def _node_name(x: Any, where: str) -> str:
    if not isinstance(x, str) or not NODE_NAME_RE.match(x):
        raise RunSpecError(f"{where}: {x!r} is not a valid node name ([A-Za-z_][A-Za-z0-9_]*)")
    return x


def _run_name(x: Any, where: str) -> str:
    if not isinstance(x, str) or not RUN_NAME_RE.match(x):
        raise RunSpecError(f"{where}: {x!r} is not a valid run name (letters, digits, '_', '.', '-'; "
                           f"it names files)")
    return x


def absolute_namespace(text: str) -> str:
    """A namespace a user typed (``--namespace finger``) read as absolute (``/finger``): every
    namespace of a run is; whether the name is valid is still checked where it is used."""
    text = text.strip()
    return text if text.startswith("/") else "/" + text


def _namespace(x: Any, where: str) -> str:
    if not isinstance(x, str) or not NAMESPACE_RE.match(x):
        raise RunSpecError(f"{where}: {x!r} is not a valid namespace (absolute, e.g. /finger or /lab/finger1)")
    return x


def _remappings(x: Any, where: str) -> dict[str, str]:
    if not isinstance(x, dict):
        raise RunSpecError(f"{where}: expected a mapping from: to, got {_kind(x)}")
    out = {}
    for k, v in x.items():
        for role, name in (("from", k), ("to", v)):
            if not isinstance(name, str) or not TOPIC_NAME_RE.match(name):
                raise RunSpecError(f"{where}.{k}: {role} name {name!r} is not a valid ROS name")
        out[k] = v
    return out


_SCALARS = (bool, int, float, str)


def _inline_params(x: Any, where: str) -> dict:
    """Check that `x` is a mapping of ROS parameter values (nested mappings become dotted names)."""
    if not isinstance(x, Mapping):
        raise RunSpecError(f"{where}: expected a mapping of parameters, got {_kind(x)}")

    def check(d: Mapping, path: str) -> dict:
        out = {}
        for k, v in d.items():
            key = f"{path}.{k}" if path else str(k)
            if not isinstance(k, str) or not k:
                raise RunSpecError(f"{where}: parameter name {k!r} is not a string")
            if k == "ros__parameters":
                raise RunSpecError(f"{where}: inline parameters are a plain mapping (name: value), "
                                   f"not the params-file form with ros__parameters")
            if isinstance(v, Mapping):
                out[k] = check(v, key)
            elif isinstance(v, list):
                kinds = {type(e) for e in v}
                if not all(isinstance(e, _SCALARS) for e in v) or len(kinds) > 1:
                    raise RunSpecError(f"{where}.{key}: a list parameter must hold values of one type "
                                       f"(bool, int, float or string), got {v!r}")
                out[k] = list(v)
            elif isinstance(v, _SCALARS):
                out[k] = v
            else:
                raise RunSpecError(f"{where}.{key}: {_kind(v)} is not a parameter value "
                                   f"(bool, int, float, string or a list of one of them)")
        return out

    return check(x, "")
