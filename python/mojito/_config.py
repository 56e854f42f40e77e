"""Config dataclasses that document themselves: each field carries its help text (and allowed choices), so the
command line, run folders and checkpoints all describe a setting the same way."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any


def option(default: Any = dataclasses.MISSING, help: str = "", *, factory: Callable[[], Any] | None = None,
           choices: Sequence[Any] | None = None) -> Any:
    """A dataclass field with its help text (and the values it may take, if it is a choice)."""
    metadata = {"help": help, "choices": tuple(choices) if choices is not None else None}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def field_help(field: dataclasses.Field) -> str:
    """A field's help text followed by its default, for `--help`."""
    default = field.default_factory() if field.default_factory is not dataclasses.MISSING else field.default
    text = field.metadata.get("help", "")
    return f"{text} (default {default!r})" if text else f"default {default!r}"


def field_choices(field: dataclasses.Field) -> tuple[Any, ...] | None:
    return field.metadata.get("choices")


def tuples(value: Any) -> Any:
    """Lists (from YAML / JSON) back into the tuples that frozen config dataclasses hold."""
    return tuple(tuples(v) for v in value) if isinstance(value, (list, tuple)) else value


def from_dict(cls: type, values: dict[str, Any], what: str = "") -> Any:
    """`cls(**values)` with lists turned back into tuples; unknown fields are a ValueError naming them."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"{what or cls.__name__}: unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**{k: tuples(v) for k, v in values.items()})
