"""Command-line flags from config dataclasses: one flag per field (same name, dashes for underscores), its help
and choices taken from the field (`mojito._config.option`), so a config and its command line never drift apart.

Flags default to None ("not given"), so defaults, a YAML file and the flags can be layered: `config_from_args`.
A `dict` field (model overrides) becomes repeatable `--set KEY=VALUE`; a `tuple[int, ...]` field takes
comma-separated integers; a `bool` field is a switch.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterable
from typing import Any

from mojito._config import field_choices, field_help, from_dict


def _int_tuple(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from err


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, *, skip: Iterable[str] = ()) -> None:
    """One flag per field of dataclass `cls` (except `skip`)."""
    skip = set(skip)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag, kind = "--" + f.name.replace("_", "-"), str(f.type)
        if kind.startswith("dict"):
            parser.add_argument("--set", dest=f.name, action="append", default=None, metavar="KEY=VALUE",
                                help=f"{f.metadata.get('help', '')}: KEY=VALUE, repeatable (values read as YAML)")
        elif kind == "bool":
            parser.add_argument(flag, dest=f.name, action="store_true", default=None, help=field_help(f))
        else:
            types = {"int": int, "float": float, "str": str, "tuple[int, ...]": _int_tuple}
            if kind not in types:
                raise TypeError(f"{cls.__name__}.{f.name}: no command-line form for type {kind}")
            parser.add_argument(flag, dest=f.name, type=types[kind], default=None, choices=field_choices(f),
                                help=field_help(f))


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """`--set KEY=VALUE` items -> {KEY: VALUE}, each value read as YAML (numbers, lists, booleans)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out[key] = yaml.safe_load(text)
    return out


def config_from_args(cls: type, args: argparse.Namespace, base: dict[str, Any] | None = None, **fixed: Any) -> Any:
    """`cls` from its defaults, then `base` (e.g. a YAML file's values), then the flags given, then `fixed`."""
    values: dict[str, Any] = dict(base or {})
    for f in dataclasses.fields(cls):
        v = getattr(args, f.name, None)
        if v is None:
            continue
        if str(f.type).startswith("dict"):
            v = {**values.get(f.name, {}), **parse_overrides(v)}
        values[f.name] = v
    values.update(fixed)
    return from_dict(cls, values)


def load_yaml_config(path: str | None, cls: type, section: str) -> dict[str, Any]:
    """The values of a YAML config file (its `section` mapping if it has one); {} without a file."""
    if not path:
        return {}
    import yaml

    with open(path) as f:
        values = yaml.safe_load(f) or {}
    if not isinstance(values, dict):
        raise ValueError(f"{path}: a config file is a YAML mapping of {cls.__name__} fields")
    values = values.get(section, values)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"{path}: unknown {cls.__name__} fields {sorted(unknown)}")
    return values
