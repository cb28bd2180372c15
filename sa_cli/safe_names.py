"""Names from recordings and inputs made safe as path components, and paths from inputs kept confined.

A trial id, goal name or subject id comes from a file someone else wrote; when it becomes part of a
path (``logs/<trial id>.mcap``, ``frames/<trial id>_00012.png``) it must not climb out of the folder
(``../../x``), name an absolute path (``/etc/x``), hide the file (``.x``), carry NUL or newlines, or
exceed the file system's 255-byte limit. `safe_component` percent-encodes every byte outside
``[A-Za-z0-9_-]`` and ``.`` (and ``%`` itself), so the mapping is reversible (`name_from_component`)
and distinct names give distinct components; a leading ``.`` is encoded too. Names whose encoding is
longer than `MAX_COMPONENT` keep a prefix and a SHA-256 tag (still distinct, no longer reversible).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from urllib.parse import unquote_to_bytes

from sa_cli.errors import ConfigError, SaError

MAX_COMPONENT = 200  # bytes: leaves room for suffixes (".mcap", "_00012.png", ".tmp") under 255
_SAFE = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-.")
EMPTY = "%"  # the component of the empty name (no encoding produces a lone '%')


def safe_component(name: str, max_len: int = MAX_COMPONENT) -> str:
    """`name` as one safe, reversible path component (percent-encoding of unsafe bytes).

    Examples:
        >>> safe_component("S01_reach_bowl_r1")
        'S01_reach_bowl_r1'
        >>> safe_component("../../evil")
        '%2E.%2F..%2Fevil'
        >>> safe_component("/abs/path")
        '%2Fabs%2Fpath'
    """
    raw = str(name).encode("utf-8", "surrogatepass")
    if not raw:
        return EMPTY
    out = []
    for i, byte in enumerate(raw):
        if byte in _SAFE and not (i == 0 and byte == 0x2E):
            out.append(chr(byte))
        else:
            out.append(f"%{byte:02X}")
    text = "".join(out)
    if len(text) > max_len:
        tag = hashlib.sha256(raw).hexdigest()[:16]
        head = text[: max_len - len(tag) - 1]
        if "%" in head[-2:]:  # do not cut an escape in half
            head = head[: head.rindex("%")]
        text = f"{head}~{tag}"
    return text


def name_from_component(component: str) -> str:
    """The name a (not shortened) `safe_component` came from."""
    if component == EMPTY:
        return ""
    return unquote_to_bytes(component).decode("utf-8", "surrogatepass")


def confined(
    base: str | Path,
    relative: str | Path,
    what: str,
    source: str | Path | None = None,
    error: type[SaError] = ConfigError,
) -> Path:
    """`base / relative`, refused when it resolves outside `base` (``..``, absolute paths, symlinks).

    Args:
        base: the folder the path must stay in.
        relative: the path as written in the input.
        what: what the path is, for the message ("storage file", "goals file").
        source: the file that named the path (for the message; default `base`).
        error: the `SaError` subclass raised (`ConfigError`; `LogFormatError` for a recording's own files).

    Raises:
        ConfigError (or `error`): the path leaves `base` or holds a NUL byte.
    """
    text = str(relative)
    where = source if source is not None else base
    if "\0" in text:
        raise error(f"{what} {text!r} holds a NUL byte", where)
    root = Path(base).resolve()
    target = (root / text).resolve()
    if target != root and root not in target.parents:
        raise error(f"{what} {text!r} points outside {root}", where)
    return target
