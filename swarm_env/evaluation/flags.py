"""Command-line flags from settings dataclasses: one definition of each setting.

A setting's name, type and default are the dataclass field's; its help text is the field's
attribute docstring (the string literal under the field, as in Gymnasium and CleanRL). So a
new setting shows up in ``--help`` without touching any parser. ``swarm-eval`` builds its
controller flags from every registered controller's ``settings_class``; ``swarm-train`` its
whole parser from its settings dataclass.

Supported field types: ``bool`` (``--x/--no-x``), ``int``, ``float``, ``str``, ``Literal[...]``
(choices), each optionally ``| None``, ``tuple[float, ...]`` (one or more values) and
``float | tuple[float, ...]`` (one value stays a number, several make a tuple).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import types
import typing
from functools import cache
from typing import Any, Literal, Protocol

_SCALARS = (bool, int, float, str)


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass and its bases: field name -> first paragraph."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                text = inspect.cleandoc(after.value.value).split("\n\n")[0]
                docs[node.target.id] = " ".join(text.replace("``", "").split())
    return docs


def _scalar_or_tuple(values: list[Any]) -> Any:
    """One or more parsed values: a single one stays a scalar, several become a tuple."""
    return values[0] if len(values) == 1 else tuple(values)


def argument_options(cls: type, name: str) -> dict[str, Any]:
    """``argparse.add_argument`` keywords for field ``name`` of dataclass ``cls`` (no default, no help).

    Raises:
        TypeError: a field type the helper cannot express, naming the class, field and type.
    """
    hint = typing.get_type_hints(cls)[name]
    args = [a for a in typing.get_args(hint) if a is not type(None)] if _is_union(hint) else [hint]
    scalars = [a for a in args if a in _SCALARS]
    tuples = [a for a in args if typing.get_origin(a) is tuple]
    literals = [a for a in args if typing.get_origin(a) is Literal]
    if literals and len(args) == 1:
        choices = typing.get_args(literals[0])
        return {"type": type(choices[0]), "choices": choices, "metavar": "{" + ",".join(map(str, choices)) + "}"}
    if args == [bool]:
        return {"action": argparse.BooleanOptionalAction}
    if len(scalars) == 1 and not tuples and len(args) == 1:
        return {"type": scalars[0]}
    if len(scalars) == 1 and len(tuples) == 1 and len(args) == 2:
        return {"type": scalars[0], "nargs": "+", "finish": _scalar_or_tuple}
    if not scalars and len(tuples) == 1 and len(args) == 1:
        inner = [a for a in typing.get_args(tuples[0]) if a is not Ellipsis]
        if len(inner) == 1 and inner[0] in _SCALARS:
            return {"type": inner[0], "nargs": "+", "finish": tuple}
    raise TypeError(f"{cls.__name__}.{name}: no command-line form for type {hint!r}")


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def flag_name(name: str) -> str:
    return "--" + name.replace("_", "-")


def finish_value(cls: type, name: str, value: Any) -> Any:
    """Turn what argparse parsed into the field's value (``nargs="+"`` lists into scalar or tuple).

    A list for a field that takes one value (a flag shared with a field that takes several)
    gives its single value; longer, it is passed on for the dataclass to reject.
    """
    if not isinstance(value, list):
        return value
    finish = argument_options(cls, name).get("finish")
    if finish is not None:
        return finish(value)
    return value[0] if len(value) == 1 else value


def field_default(cls: type, name: str) -> Any:
    """The default of field ``name`` (``dataclasses.MISSING`` when it has none)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def describe_default(value: Any) -> str:
    if value is dataclasses.MISSING:
        return "required"
    if isinstance(value, bool):
        return "on" if value else "off"
    return "none" if value is None else str(value)


class ArgumentAdder(Protocol):
    """What flags are added to: an ``argparse.ArgumentParser`` or one of its argument groups."""

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        """Add one flag, as :meth:`argparse.ArgumentParser.add_argument`."""


def add_dataclass_arguments(parser: ArgumentAdder, cls: type, defaults: bool = True, prefix: str = "") -> list[str]:
    """Add one flag per field of dataclass ``cls``; returns the field names.

    Args:
        parser: where to add the flags.
        cls: the settings dataclass.
        defaults: ``True``: the field defaults are the flags' defaults (a field without one is a
            required flag); ``False``: every flag defaults to ``None`` ("not given").
        prefix: a namespace for the flags: field ``horizon`` with prefix ``shield`` is the flag
            ``--shield-horizon``, parsed into ``shield.horizon`` (:func:`given_values` reads them).
    """
    docs = field_docs(cls)
    names = []
    for f in dataclasses.fields(cls):
        options = argument_options(cls, f.name)
        options.pop("finish", None)
        default = field_default(cls, f.name)
        if default is dataclasses.MISSING and defaults:
            options["required"] = True
        options["default"] = default if defaults and default is not dataclasses.MISSING else None
        text = docs.get(f.name, "")
        options["help"] = f"{text} (default: {describe_default(default)})".strip()
        if prefix and "action" not in options and "metavar" not in options:
            options["metavar"] = f.name.upper()  # not the dotted destination
        flag = flag_name(f"{prefix}_{f.name}" if prefix else f.name)
        parser.add_argument(flag, dest=_dest(prefix, f.name), **options)
        names.append(f.name)
    return names


def _dest(prefix: str, name: str) -> str:
    """Where a (namespaced) field's flag is parsed to: a dot cannot occur in a field name, so no two collide."""
    return f"{prefix}.{name}" if prefix else name


def given_values(cls: type, namespace: argparse.Namespace, prefix: str = "") -> dict[str, Any]:
    """The fields of ``cls`` whose flags were given (added with ``defaults=False``), finished to field values."""
    values = {f.name: getattr(namespace, _dest(prefix, f.name)) for f in dataclasses.fields(cls)}
    return {name: finish_value(cls, name, value) for name, value in values.items() if value is not None}


def dataclass_from_args(cls: type, namespace: argparse.Namespace) -> Any:
    """Build ``cls`` from the parsed flags that :func:`add_dataclass_arguments` added."""
    values = {f.name: finish_value(cls, f.name, getattr(namespace, f.name)) for f in dataclasses.fields(cls)}
    return cls(**values)
