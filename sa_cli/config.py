"""Configuration: frozen dataclasses, loaded from TOML, overridden by flags, validated once.

Each concern has its own config dataclass (`InferenceConfig` in `sa_cli.algorithms.inference`,
`DockingConfig` in perception, ...), which names its TOML table in a class attribute
(``section: ClassVar[str] = "docking"``). This module holds the shared machinery: a TOML file holds one
table per concern (``[inference]``, ``[docking]``...), `build_config` reads the table the class names,
nested tables map onto nested dataclasses, and dotted overrides (``rbii.kappa=0.4``) come from the
command line.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from sa_cli.errors import ConfigError

C = TypeVar("C")


def load_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """Read a TOML file.

    Args:
        path: the file.
        what: what the file is, for the error message ("config file", "study design", ...).

    Raises:
        ConfigError: the file is missing or not valid TOML.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise ConfigError(f"{what} is a directory, not a TOML file", path)
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ConfigError(f"{what} of {size:,} bytes is too large for a TOML file", path)
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{what} not found", path) from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what}: {exc.strerror}", path) from None
    return parse_toml(data, path, what)


MAX_TOML_BYTES = 16 << 20  # configs, designs and topic maps are a few KB


def parse_toml(data: bytes | str, path: str | Path | None = None, what: str = "config file") -> dict[str, Any]:
    """Parse TOML text or bytes; every way it can be wrong is one `ConfigError` naming `path`.

    Handles what `tomllib` itself does not turn into `TOMLDecodeError`: UTF-16 (a BOM) and other
    non-UTF-8 or binary files, and nesting so deep that the parser recurses out of stack.

    Raises:
        ConfigError: not UTF-8 text, binary, too deeply nested, or invalid TOML.
    """
    if isinstance(data, bytes):
        if data.startswith((b"\xff\xfe", b"\xfe\xff")):
            raise ConfigError(f"{what} is UTF-16 text; save it as UTF-8", path)
        if b"\0" in data:
            raise ConfigError(f"{what} is a binary file, not TOML text", path)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{what} is not UTF-8 text (byte {exc.start})", path) from None
    else:
        text = data
    text = text.removeprefix("\ufeff")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", path) from None
    except RecursionError:
        raise ConfigError(f"{what} nests tables/arrays too deeply", path) from None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return from_dict(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        if float in args and isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        for arg in args:
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} does not fit {hint}")
    if origin is typing.Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item_args = typing.get_args(hint)
        item = item_args[0] if item_args else Any
        return tuple(_coerce(v, item, where) for v in value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):  # nan / inf in TOML: never a usable rate, scale, height or κ
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[C], data: Mapping[str, Any], where: str = "") -> C:
    """Build the dataclass `cls` from a mapping, rejecting unknown keys and ill-typed values.

    Raises:
        ConfigError: an unknown key or a value of the wrong type (the message names the dotted key).
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - names
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"unknown option(s): {', '.join(prefix + k for k in sorted(unknown))}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate()
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``a.b=value`` (value read as a TOML value, bare words as strings)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} is not KEY=VALUE")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().split("."), value


def merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge two nested mappings (values of `overrides` win)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def build_config(
    cls: type[C],
    section: str | None = None,
    path: str | Path | None = None,
    overrides: list[str] | None = None,
) -> C:
    """Effective config = defaults ← TOML file section ← ``KEY=VALUE`` overrides, validated once.

    Args:
        cls: the config dataclass.
        section: the TOML table holding this concern; default ``cls.section`` (the whole file for a class
            without one).
        path: optional TOML file.
        overrides: ``dotted.key=value`` strings from the command line.

    Raises:
        ConfigError: unknown keys, wrong types, failed validation.
    """
    if section is None:
        section = section_of(cls)
    data: dict[str, Any] = {}
    if path is not None:
        data = load_toml(path)
        if section is not None:
            table = data.get(section, {})
            if not isinstance(table, dict):
                raise ConfigError(f"[{section}] must be a table, got {table!r}", path)
            data = dict(table)
    file_data = data
    for text in overrides or []:
        keys, value = parse_override(text)
        nested: dict[str, Any] = {keys[-1]: value}
        for k in reversed(keys[:-1]):
            nested = {k: nested}
        data = merge(data, nested)
    base = dataclasses.asdict(cls())  # type: ignore[call-overload]  # C is any config dataclass, not bound
    if path is not None:  # a bad value in the file is the file's error (the message names it)
        try:
            from_dict(cls, merge(base, file_data), section or "")
        except ConfigError as exc:
            raise ConfigError(exc.message, exc.path or path) from None
    return from_dict(cls, merge(base, data), section or "")


def section_of(cls: type) -> str | None:
    """The TOML table of the config dataclass `cls` (its ``section`` class attribute), None without one."""
    section = getattr(cls, "section", None)
    return section if isinstance(section, str) else None


def replace(obj: C, **changes: Any) -> C:
    """`dataclasses.replace` that re-runs validation."""
    new = dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    for key, value in changes.items():  # command-line values (--rate inf, --camera-height nan) as from TOML
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    validate = getattr(new, "validate", None)
    if callable(validate):
        validate()
    return new


@dataclasses.dataclass(frozen=True)
class StatsConfig:
    """``[stats]``: which trials the statistics of `sa stats summarize` use (docs/statistics.md).

    Attributes:
        inference_stages: stages whose trials the inference statistics and Fig 6.6–6.8 score; default the
            dissertation's: stage-one teleoperation ("without autonomy assistance", §6.6.3.1). The
            β-training stage is never scored (β* was fitted on it).
        beta_stage: the stage β* is fitted on (`sa fit-beta --stage`).
    """

    section: ClassVar[str] = "stats"  # its table in a TOML config (sa_cli.config.build_config)

    inference_stages: tuple[str, ...] = ("teleop",)
    beta_stage: str = "training"

    def validate(self) -> None:
        """Raises: ConfigError when no inference stage is named."""
        if not self.inference_stages or not all(str(s).strip() for s in self.inference_stages):
            raise ConfigError("stats.inference_stages must name at least one stage")
