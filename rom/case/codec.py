"""Strict, lossless conversion between frozen dataclasses and plain dicts (TOML / JSON).

Every case object of shaftrom is a frozen dataclass. This module turns such a tree into a plain
mapping for TOML or JSON and back, refusing unknown keys, missing keys and wrong types with a
message that names the offending path and the allowed keys. A stable content hash is computed
from the canonical JSON form, so two equal cases hash equally across sessions and machines.

Conventions
-----------
- ``None`` fields are omitted on output (TOML has no null) and restored from the default.
- ``tuple[X, ...]`` fields become arrays (of tables when ``X`` is a dataclass).
- A union of dataclasses is tagged by the class attribute ``KIND`` written as the key ``kind``.
- A field named ``sources`` of type ``tuple[tuple[str, str], ...]`` is written as a table
  ``{field: source}``: the provenance of the sibling fields.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

T = TypeVar("T")

#: Version tag mixed into every content hash; bump when the meaning of a field changes.
HASH_SCHEMA = "shaftrom.case/1"


class CaseFormatError(ValueError):
    """A case file or mapping does not match the case schema."""


def to_dict(obj: Any) -> Any:
    """Convert a dataclass tree into plain Python containers (dict, list, float, str, ...)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, Any] = {}
        kind = getattr(type(obj), "KIND", None)
        if kind is not None:
            out["kind"] = kind
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None:
                continue
            if f.name == "sources":
                out[f.name] = {k: v for k, v in value}
            else:
                out[f.name] = to_dict(value)
        return out
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if obj is None:
        return None
    if isinstance(obj, float | int | str | bool):
        return obj
    raise TypeError(f"cannot serialise {type(obj).__name__}: {obj!r}")


def content_hash(obj: Any) -> str:
    """Stable SHA-256 hex digest of a dataclass tree (canonical JSON, sorted keys)."""
    canonical = json.dumps(
        {"schema": HASH_SCHEMA, "data": to_dict(obj)}, sort_keys=True, separators=(",", ":")
    )
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def _is_union(tp: Any) -> bool:
    return get_origin(tp) in (Union, types.UnionType)


def _convert(tp: Any, value: Any, path: str) -> Any:
    if tp is Any:
        return value
    if _is_union(tp):
        args = [a for a in get_args(tp) if a is not type(None)]
        if value is None:
            return None
        dc_args = [a for a in args if dataclasses.is_dataclass(a)]
        if len(dc_args) > 1:
            if not isinstance(value, dict) or "kind" not in value:
                kinds = ", ".join(repr(a.KIND) for a in dc_args)
                raise CaseFormatError(f"{path}: a table with key 'kind' (one of {kinds}) is needed")
            for a in dc_args:
                if value["kind"] == a.KIND:
                    return from_dict(a, value, path)
            kinds = ", ".join(repr(a.KIND) for a in dc_args)
            raise CaseFormatError(f"{path}.kind = {value['kind']!r} is not one of {kinds}")
        if len(args) == 1:
            return _convert(args[0], value, path)
        raise TypeError(f"unsupported union at {path}: {tp}")
    origin = get_origin(tp)
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise CaseFormatError(f"{path}: expected an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise CaseFormatError(f"{path}: expected {len(args)} entries, got {len(value)}")
        return tuple(
            _convert(a, v, f"{path}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=False))
        )
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, path)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CaseFormatError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseFormatError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise CaseFormatError(f"{path}: expected a string, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise CaseFormatError(f"{path}: expected true or false, got {value!r}")
        return value
    raise TypeError(f"unsupported field type at {path}: {tp}")


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, strictly.

    Raises
    ------
    CaseFormatError
        On unknown keys, missing required keys or values of the wrong type; the message names
        the path (``material.rheology.wall_slip_length_m``) and the allowed keys.
    """
    name = path or cls.__name__
    if not isinstance(data, dict):
        raise CaseFormatError(f"{name}: expected a table, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    data = dict(data)
    kind = getattr(cls, "KIND", None)
    if "kind" in data:
        if kind is None or data["kind"] != kind:
            raise CaseFormatError(f"{name}.kind = {data['kind']!r} does not fit {cls.__name__}")
        del data["kind"]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise CaseFormatError(
            f"{name}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for fname, f in fields.items():
        sub = f"{name}.{fname}" if name else fname
        if fname not in data:
            no_default = (
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            )
            if no_default:
                raise CaseFormatError(f"{sub}: required key is missing")
            continue
        if fname == "sources":
            value = data[fname]
            if not isinstance(value, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in value.items()
            ):
                raise CaseFormatError(f'{sub}: expected a table of field = "source" strings')
            kwargs[fname] = tuple(sorted(value.items()))
        else:
            kwargs[fname] = _convert(hints[fname], data[fname], sub)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # pragma: no cover - signature mismatch is a programming error
        raise CaseFormatError(f"{name}: {exc}") from exc


__all__ = ["CaseFormatError", "content_hash", "from_dict", "to_dict"]
