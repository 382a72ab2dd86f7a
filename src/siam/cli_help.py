"""Help text for the ``siam`` commands, read from the configuration dataclasses.

Each field's help is the string literal under it (the attribute-docstring convention tyro reads
too). ``siam model --help`` shows the options people change; ``--help STAGE`` one stage's
settings; ``--help-all`` every flag (tyro's own listing).
"""

from __future__ import annotations

import ast
import inspect
import textwrap
import types
import typing
from dataclasses import MISSING, Field, fields, is_dataclass
from functools import cache
from pathlib import Path


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its docstring, over ``cls`` and its dataclass bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body
        for node, after in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                    and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls, include_extras=True)


def _strip(tp):
    """The type under ``Annotated`` / tyro markers."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _nested(tp) -> type | None:
    tp = _strip(tp)
    return tp if isinstance(tp, type) and is_dataclass(tp) else None


def _default(f: Field):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def _metavar(tp) -> str:
    tp = _strip(tp)
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) is typing.Literal:
        return "{" + ",".join(map(str, typing.get_args(tp))) + "}"
    if args and typing.get_origin(tp) in (typing.Union, types.UnionType):
        return _metavar(args[0]) + "|None"
    names = {int: "INT", float: "FLOAT", str: "STR", Path: "PATH"}
    return names.get(tp, getattr(tp, "__name__", str(tp)).upper())


@cache
def options(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Every flag of ``cls``: (flag, metavar, default, help); nested settings as ``prefix.name``."""
    rows = []
    hints = _hints(cls)
    for f in fields(cls):
        tp = hints[f.name]
        sub = _nested(tp)
        if sub is not None:
            rows += options(sub, f"{prefix}{f.name.replace('_', '-')}.")
            continue
        name = _cli_name(tp, f.name)
        default = _default(f)
        doc = field_docs(cls).get(f.name, "")
        if _strip(tp) is bool:
            flag = f"--{prefix}{name}, --{prefix}no-{name}"
            rows.append((flag, "", str(default), doc))
        else:
            rows.append((f"--{prefix}{name}", _metavar(tp), "required" if default is MISSING else str(default), doc))
    return rows


def _cli_name(tp, field_name: str) -> str:
    for meta in getattr(tp, "__metadata__", ()):
        name = getattr(meta, "name", None)
        if isinstance(name, str):
            return name
    return field_name.replace("_", "-")


def _format(rows: list[tuple[str, str, str, str]], width: int = 100) -> str:
    out = []
    for flag, metavar, default, doc in rows:
        out.append(f"  {flag} {metavar}".rstrip())
        text = f"{doc} (default: {default})" if doc else f"(default: {default})"
        out += textwrap.wrap(text, width, initial_indent="      ", subsequent_indent="      ")
    return "\n".join(out)


def short_help(cls: type, command: str, common: tuple[str, ...], positional: tuple[str, ...] = ()) -> str:
    """The usage line, the description, the ``common`` flags and how to see the rest."""
    rows = options(cls)
    by_flag = {r[0].split(",")[0].removeprefix("--"): r for r in rows}
    lines = [f"usage: siam {command} [OPTIONS] {' '.join(p.upper() for p in positional)}".rstrip(), "",
             " ".join((cls.__doc__ or "").split()), ""]
    for p in positional:
        lines += [f"  {p.upper()}", *textwrap.wrap(field_docs(cls).get(p, ""), 94, initial_indent="      ",
                                                       subsequent_indent="      ")]
    lines += ["", "options people change:", _format([by_flag[c] for c in common]), ""]
    groups = setting_groups(cls)
    if groups:
        lines += [f"groups of settings (siam {command} --help GROUP lists one):"]
        lines += [f"  {name:<12} {doc}" for name, doc in groups.items()]
        lines.append("")
    lines.append(f"every flag: siam {command} --help-all")
    return "\n".join(lines) + "\n"


def setting_groups(cls: type) -> dict[str, str]:
    """The nested settings groups of ``cls`` (field name -> the group's description), in order."""
    hints = _hints(cls)
    return {f.name: " ".join((_nested(hints[f.name]).__doc__ or "").split()) for f in fields(cls)
            if _nested(hints[f.name]) is not None}


def group_help(cls: type, command: str, group: str) -> str | None:
    """The flags of one nested settings group, or None when ``cls`` has no such group."""
    hints = _hints(cls)
    match = [f for f in fields(cls) if f.name == group.replace("-", "_") and _nested(hints[f.name]) is not None]
    if not match:
        return None
    sub = _nested(hints[match[0].name])
    head = f"siam {command} --{group}.*: {' '.join((sub.__doc__ or '').split())}"
    return head + "\n\n" + _format(options(sub, f"{group}.")) + "\n"


def prefixes(cls: type, prefix: str = "") -> dict[type, list[str]]:
    """Every nested settings class of ``cls`` and the flag prefixes it takes (``cloud.``)."""
    found: dict[type, list[str]] = {cls: [prefix]} if not prefix else {}
    hints = _hints(cls)
    for f in fields(cls):
        sub = _nested(hints[f.name])
        if sub is not None:
            here = f"{prefix}{f.name.replace('_', '-')}."
            found.setdefault(sub, []).append(here)
            for k, v in prefixes(sub, here).items():
                found.setdefault(k, []).extend(v)
    return found


def prefixed(problems: list[str], prefix: str) -> list[str]:
    """Problems naming a nested config's flags (``--voxel: ...``) as the command takes them."""
    return [f"--{prefix}{p[2:]}" if p.startswith("--") else p for p in problems]
