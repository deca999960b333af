"""Settings dataclasses that document, check and expose themselves: one definition per training.

A field's docstring (the string literal under it) is its help text; ``field(metadata=...)`` may give
its ``range`` (inclusive), ``choices`` and ``unit``. ``check_ranges`` refuses a value outside them
with one line naming the field; ``add_arguments`` turns the fields into argparse options
(``--memory-units``), and ``from_arguments`` builds the dataclass back from the parsed options, so
a command line can never offer less, or other, than the dataclass.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import re
import textwrap
import typing
from typing import Any, Iterable


def field_docs(cls) -> dict[str, str]:
    """The string literal under each annotated field of a dataclass (its attribute docstring)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        if not tree.body or not isinstance(tree.body[0], ast.ClassDef):
            continue
        body = tree.body[0].body
        for node, nxt in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def help_text(doc: str) -> str:
    """A field's docstring up to its first sentence that starts "Measured": what was measured, on
    which plant, stays beside the code and in docs/training.md, not in ``--help``, where it would
    outlive the plant it was measured on."""
    return re.split(r"(?:^|(?<=[.;:)]) )Measured\b", doc, maxsplit=1)[0].strip()


def check_ranges(settings) -> None:
    """ValueError (one line, the field, the value, the limit) for a value outside its metadata."""
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        choices = f.metadata.get("choices")
        if choices is not None and value not in choices:
            raise ValueError(f"{f.name} must be one of {', '.join(map(str, choices))}, got {value!r}")
        bounds = f.metadata.get("range")
        if bounds is None or value is None:
            continue
        values = value if isinstance(value, (tuple, list)) else (value,)
        lo, hi = bounds
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                unit = f" {f.metadata['unit']}" if f.metadata.get("unit") else ""
                raise ValueError(f"{f.name} must be in [{lo:g}, {hi:g}]{unit}, got {v!r}")


def _base_type(annotation) -> tuple[type, bool]:
    """(element type, is a tuple) of a field's annotation: int, float, str, bool, tuple[float, ...]."""
    if isinstance(annotation, str):
        annotation = eval(annotation, vars(typing), {})  # the module's `from __future__ import annotations`
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    origin = typing.get_origin(annotation)
    if origin in (tuple, list):
        return args[0], True
    if args and origin is not None:  # X | None
        return _base_type(args[0])
    return annotation, False


def add_arguments(parser: argparse.ArgumentParser, cls, skip: Iterable[str] = ()) -> None:
    """One option per field of ``cls`` (but ``skip``): its type, default, choices and docstring."""
    docs, skip = field_docs(cls), set(skip)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init:
            continue
        kind, many = _base_type(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        unit = f" [{f.metadata['unit']}]" if f.metadata.get("unit") else ""
        text = f"{help_text(docs.get(f.name, ''))}{unit} (default {default!r})".strip().replace("%", "%%")
        option = "--" + f.name.replace("_", "-")
        if kind is bool:
            parser.add_argument(option, action=argparse.BooleanOptionalAction, default=default, help=text)
        elif kind in (int, float, str):
            parser.add_argument(option, type=kind, default=default, help=text, nargs="+" if many else None,
                                choices=f.metadata.get("choices"), dest=f.name)
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: no command-line form for {hints[f.name]!r}")


def from_arguments(cls, args: argparse.Namespace, **extra: Any):
    """``cls`` from parsed options (tuples back to tuples), with ``extra`` fields set directly."""
    values = dict(extra)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in values or not hasattr(args, f.name):
            continue
        value = getattr(args, f.name)
        values[f.name] = tuple(value) if _base_type(hints[f.name])[1] and value is not None else value
    return cls(**values)
