"""Configuration fields declared once: their metadata, value checks, TOML tables and flags.

A config dataclass declares each field with :func:`opt`, which stores a :class:`Meta`
(help, kind, range, choices, whether a change blocks ``--resume``, whether it is a
command-line flag or a TOML key) in the field's metadata. From that one declaration:

* :func:`check` checks a value (type, boolean, range, choices) and normalizes it,
  with a message naming where the value came from (a flag, ``FILE: [table] key`` or
  the field);
* :func:`add_flags` generates the ``argparse`` flags, and :func:`given_flags` reads
  them back (values arrive as text and are converted by :func:`from_text`, so that a
  bad value is one line naming the flag, not argparse's usage dump);
* :func:`table_fields` checks a TOML table's keys (unknown keys are refused, naming
  the allowed ones) and records where each value came from;
* :func:`resume_fields` lists the fields whose change blocks a resume.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from estimators.validation import integer, number

from ..budget import Budget

__all__ = ["Meta", "opt", "metas", "check", "from_text", "add_flags", "given_flags",
           "flag_of", "table_fields", "resume_fields"]

#: value kinds: what a field holds and how its text is read
KINDS = ("int", "float", "bool", "choice", "str", "budget", "ints", "table", "grid")
#: the allowed values of the kinds that say them by themselves
FIXED_WORDS = {"bool": "true or false",
               "budget": "a positive number of vehicle-seconds, inf, fig8 or task",
               "ints": "one or more positive integers", "table": "a table of names and values",
               "grid": "a table of non-empty lists of values"}


@dataclass(frozen=True)
class Meta:
    """What a config field is: help, kind and allowed values, and where it may be set.

    ``lo``/``hi`` bound ``int`` and ``float`` fields (``lo_open``/``hi_open``: the bound
    itself excluded; floats are finite); ``choices`` those of a ``choice``; ``nullable``
    allows None (written ``none`` on the command line and in TOML). ``resume``: a change
    of this field blocks ``--resume``; ``flag`` and ``toml``: it may be set by a
    ``coopnav train`` flag, by a key of a config file.
    """

    help: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False
    resume: bool = True
    flag: bool = True
    toml: bool = True
    metavar: str | None = None
    #: the allowed values in words, where the kind alone does not say them
    words: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")

    def allowed(self) -> str:
        """The allowed values, in words (for messages and help)."""
        none = " or none" if self.nullable else ""
        if self.words:
            return self.words + none
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices) + none
        if self.kind in FIXED_WORDS:
            return FIXED_WORDS[self.kind]
        if self.kind in ("int", "float"):
            word = "an integer" if self.kind == "int" else "a finite number"
            lo = -math.inf if self.lo is None else self.lo
            hi = math.inf if self.hi is None else self.hi
            if math.isinf(lo) and math.isinf(hi):
                return word + none
            if math.isinf(hi):
                return f"{word} {'>' if self.lo_open else '>='} {lo:g}{none}"
            return (f"{word} in {'(' if self.lo_open else '['}{lo:g}, {hi:g}"
                    f"{')' if self.hi_open else ']'}{none}")
        return "a string" + none


def opt(default: Any = dataclasses.MISSING, *, help: str, kind: str, **meta: Any) -> Any:
    """A dataclass field with its :class:`Meta` (``default``: a value; a dict or list is
    copied per instance)."""
    m = {"meta": Meta(help=help, kind=kind, **meta)}
    if isinstance(default, (dict, list)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=m)
    return dataclasses.field(default=default, metadata=m)


def metas(cls: Any) -> dict[str, Meta]:
    """Field name -> :class:`Meta` of a config dataclass, in declaration order."""
    return {f.name: f.metadata["meta"] for f in dataclasses.fields(cls) if "meta" in f.metadata}


def check(meta: Meta, name: str, value: Any, label: str | None = None) -> Any:
    """``value`` checked against ``meta`` and normalized (an int, a float, a bool, a
    choice or None, a budget's recorded value, a list of ints, a dict).

    Raises
    ------
    ValueError
        One line: ``label`` (default ``name``), what is allowed, and the value.
    """
    label = label or name
    bad = ValueError(f"{label} must be {meta.allowed()}, got {value!r}")
    if value is None or (meta.nullable and isinstance(value, str) and value == "none"):
        if meta.nullable:
            return None
        raise bad
    k = meta.kind
    if k in ("int", "float"):
        try:
            if k == "int":
                return integer(label, value, -2**62 if meta.lo is None else int(meta.lo),
                               None if meta.hi is None else int(meta.hi))
            return number(label, value, -math.inf if meta.lo is None else meta.lo,
                          math.inf if meta.hi is None else meta.hi, lo_open=meta.lo_open,
                          hi_open=meta.hi_open)
        except ValueError:
            raise bad from None
    if k in ("bool", "choice", "str"):
        ok = isinstance(value, bool) if k == "bool" else isinstance(value, str) and (
            value in meta.choices if k == "choice" else bool(value))
        if not ok:
            raise bad
        return value
    if k == "budget":
        return Budget.parse(value, label).to_json()
    if k == "ints":
        iterable = hasattr(value, "__iter__") and not isinstance(value, (str, bytes, Mapping))
        out = list(value) if iterable else []
        if not out or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in out):
            raise bad
        return [int(v) for v in out]
    if not isinstance(value, Mapping) or not all(isinstance(key, str) for key in value):
        raise ValueError(f"{label} must be a table (of names and values), got {value!r}")
    if k == "grid":
        for key, v in value.items():
            if not isinstance(v, list) or not v:
                raise ValueError(f"{label}: {key} must be a non-empty list of values to "
                                 f"search, got {v!r}")
        if not value:
            raise ValueError(f"{label} must be a non-empty table of lists of values, got {{}}")
    return dict(value)


def from_text(meta: Meta, label: str, text: str | list[str]) -> Any:
    """A command-line value (text, or a list of texts for ``ints``) as the kind's Python
    value, then :func:`check`; one line naming ``label`` if it is not one."""
    if meta.nullable and text == "none":
        return None
    convert = {"ints": lambda t: [int(x) for x in t], "int": int, "float": float}.get(meta.kind)
    try:
        value = text if convert is None else convert(text)
    except ValueError:
        shown = " ".join(text) if meta.kind == "ints" else text
        raise ValueError(f"{label} must be {meta.allowed()}, got {shown!r}") from None
    return check(meta, label, value, label)


def flag_of(name: str) -> str:
    """The command-line flag of field ``name`` (``--n-envs`` for ``n_envs``)."""
    return "--" + name.replace("_", "-")


def _metavar(meta: Meta) -> str:
    if meta.metavar:
        return meta.metavar
    if meta.kind == "choice":
        return "{" + ",".join(meta.choices + (("none",) if meta.nullable else ())) + "}"
    return {"int": "N", "float": "X", "budget": "SECONDS", "ints": "UNITS"}.get(meta.kind,
                                                                                "TEXT")


def add_flags(parser: argparse.ArgumentParser, cls: Any, defaults: Mapping[str, str]
              ) -> None:
    """Add a flag for every field of ``cls`` whose :class:`Meta` says ``flag`` (values are
    read as text; :func:`given_flags` converts and checks them). ``defaults``: field ->
    the default as the help should state it."""
    for name, meta in metas(cls).items():
        if not meta.flag:
            continue
        help_ = meta.help.replace("%", "%%")
        if name in defaults:
            help_ += f" (default: {defaults[name]})"
        if meta.kind == "bool":
            parser.add_argument(flag_of(name), dest=name, default=None,
                                action=argparse.BooleanOptionalAction, help=help_)
        else:
            parser.add_argument(flag_of(name), dest=name, default=None,
                                nargs="+" if meta.kind == "ints" else None,
                                metavar=_metavar(meta), help=help_)


def given_flags(args: argparse.Namespace, cls: Any) -> dict[str, Any]:
    """Field -> checked value of every flag of :func:`add_flags` given on the command line."""
    out = {}
    for name, meta in metas(cls).items():
        text = getattr(args, name, None) if meta.flag else None
        if text is None:
            continue
        out[name] = text if meta.kind == "bool" else from_text(meta, flag_of(name), text)
    return out


def table_fields(cls: Any, table: Mapping[str, Any], where: str,
                 subtables: tuple[str, ...] = ()) -> tuple[dict[str, Any], dict[str, str]]:
    """The fields a TOML ``table`` sets, and where each came from (``"FILE: [t] key"``).

    ``subtables``: keys that hold a nested table handled by the caller (left out).

    Raises
    ------
    ValueError
        For a key that is not a settable field, naming ``where`` and the allowed keys.
    """
    allowed = {n for n, m in metas(cls).items() if m.toml}
    unknown = sorted(set(table) - allowed - set(subtables))
    if unknown:
        raise ValueError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    values = {k: v for k, v in table.items() if k not in subtables}
    nested = where.endswith("]")  # a table's own tables are named [table.key]
    return values, {k: f"{where[:-1]}.{k}]" if nested and isinstance(v, dict) else
                    f"{where} {k}" for k, v in values.items()}


def resume_fields(cls: Any) -> tuple[str, ...]:
    """The fields whose change between a run and its resumption is refused."""
    return tuple(n for n, m in metas(cls).items() if m.resume)


def markdown_table(cls: Any) -> str:
    """A Markdown table of every field of ``cls``: its flag, default, allowed values,
    whether a config file may set it and whether a change blocks ``--resume``."""
    rows = ["| field | flag | default | allowed | in a file | blocks resume | meaning |",
            "|---|---|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        meta = f.metadata.get("meta")
        if meta is None:
            continue
        d = f.default if f.default is not dataclasses.MISSING else f.default_factory() \
            if f.default_factory is not dataclasses.MISSING else "required"
        default = "none" if d is None else str(d).lower() if isinstance(d, bool) else \
            " ".join(map(str, d)) if isinstance(d, (tuple, list)) else \
            "{}" if isinstance(d, dict) and not d else str(d)
        flag = ""
        if meta.flag:
            flag = f"`{flag_of(f.name)}`" if meta.kind != "bool" else \
                f"`{flag_of(f.name)}`, `--no-{f.name.replace('_', '-')}`"
        rows.append(f"| `{f.name}` | {flag} | {default} | {meta.allowed()} | "
                    f"{'yes' if meta.toml else 'no'} | {'yes' if meta.resume else 'no'} | "
                    f"{meta.help.replace('|', '/')} |")
    return "\n".join(rows)
