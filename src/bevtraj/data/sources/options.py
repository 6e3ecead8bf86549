"""Strict checks of source options (``--source-option KEY=VALUE``, ``data.options`` in a config).

Command-line values arrive as YAML scalars (``6`` -> int, ``true`` -> bool, ``nope`` -> str), so a
constructor cannot trust a truthy string to mean ``True``. Each check takes the value as given
(from Python or parsed from text), returns it in its proper type, or raises a :class:`DataError`
that names the source, the option and the value: ``scenarionet option include_ego='nope': must be
true or false``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from bevtraj.conventions import AgentType
from bevtraj.data.schema import DataError


def _refuse(owner: str, name: str, value: Any, wanted: str) -> DataError:
    return DataError(f"{owner} option {name}={value!r}: {wanted}")


def as_bool(owner: str, name: str, value: Any) -> bool:
    """``True`` / ``False`` only (no truthy strings or numbers)."""
    if not isinstance(value, bool):
        raise _refuse(owner, name, value, "must be true or false")
    return value


def as_int(owner: str, name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (not a bool, not a float) in ``minimum .. maximum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise _refuse(owner, name, value, "must be an integer")
    _check_range(owner, name, value, minimum, maximum)
    return int(value)


def as_float(
    owner: str, name: str, value: Any, minimum: float | None = None, maximum: float | None = None
) -> float:
    """A finite number (int or float, not a bool) in ``minimum .. maximum``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _refuse(owner, name, value, "must be a finite number")
    _check_range(owner, name, value, minimum, maximum)
    return float(value)


def _check_range(owner: str, name: str, value: float, minimum: float | None, maximum: float | None) -> None:
    if minimum is not None and maximum is not None and not minimum <= value <= maximum:
        raise _refuse(owner, name, value, f"must be in {minimum}..{maximum}")
    if minimum is not None and value < minimum:
        raise _refuse(owner, name, value, f"must be >= {minimum}")
    if maximum is not None and value > maximum:
        raise _refuse(owner, name, value, f"must be <= {maximum}")


def as_choice(owner: str, name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if value not in choices:
        raise _refuse(owner, name, value, f"must be one of {', '.join(choices)}")
    return str(value)


def as_agent_types(owner: str, name: str, value: Any) -> tuple[AgentType, ...]:
    """Agent types: one or a list of ``AgentType`` values or names (``VEHICLE``, ``pedestrian`` ...)."""
    items = list(value) if isinstance(value, list | tuple | set | frozenset) else [value]
    known = ", ".join(t.name for t in AgentType)
    if not items:
        raise _refuse(owner, name, value, f"must name at least one agent type ({known})")
    out: list[AgentType] = []
    for item in items:
        if isinstance(item, AgentType):
            out.append(item)
        elif isinstance(item, str) and item.upper() in AgentType.__members__:
            out.append(AgentType[item.upper()])
        else:
            raise _refuse(owner, name, value, f"unknown agent type {item!r}; known types: {known}")
    return tuple(dict.fromkeys(out))


def as_size(owner: str, name: str, value: Any) -> tuple[int, int]:
    """An image size: two integers (height, width) >= 1."""
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise _refuse(owner, name, value, "must be [height, width]")
    h, w = (as_int(owner, name, v, 1) for v in value)
    return h, w
