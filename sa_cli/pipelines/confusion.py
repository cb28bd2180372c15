"""Per-subject interface confusion tables p(φ_m | φ) from prompted calibration recordings (`sa infer confusion`).

A calibration session prompts the user with one interface command at a time (argallab's
``p_phm_given_phi`` sessions: "Soft Puff", "Hard Sip", ... on `/command_prompt`, a blank prompt in
between) while the interface publishes what it registered (`/joy_sip_puff`, the classified label in
``header.frame_id``). For every prompt, the registered command is the most frequent command label
between that prompt and the next one ("none" when the interface registered no command); the
(prompted, registered) pairs give the table through `peers.confusion_from_prompts`. The tables are
written as ``sa-confusion/1`` JSON (`write_confusion`), which ``sa infer replay --methods argall-bayes
--confusion`` reads (`read_confusion`, `confusion_for`).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from sa_cli.algorithms.inference.config import ARGALL_COMMANDS
from sa_cli.algorithms.inference.peers import confusion_from_prompts
from sa_cli.errors import ConfigError, LogFormatError, SaError
from sa_cli.outputs import check_writable, write_json
from sa_cli.parallel import Progress
from sa_cli.replay import read_messages

CONFUSION_FORMAT = "sa-confusion/1"


def read_confusion(path: str | Path) -> dict[str, np.ndarray]:
    """Read per-subject interface confusion tables p(φ_m | φ) for ``argall-bayes`` (docs/methods.md).

    The JSON is ``{"format": "sa-confusion/1", "commands": [...], "subjects": {"S01": [[4 floats] × 4]}}``
    with rows = intended, columns = registered command, in the order of ``commands``, which must be
    `ARGALL_COMMANDS` (soft_puff, soft_sip, hard_sip, hard_puff). `write_confusion` writes it.

    Returns:
        Subject → (4, 4) table.

    Raises:
        ConfigError: unreadable file, another format or command order, or a table that is not 4 × 4
            probabilities with rows summing to 1.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError("confusion file not found", path) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read confusion tables: {exc}", path) from None
    if not isinstance(doc, dict) or doc.get("format") != CONFUSION_FORMAT:
        raise ConfigError(f"not a {CONFUSION_FORMAT} file (see docs/methods.md)", path)
    if list(doc.get("commands", [])) != list(ARGALL_COMMANDS):
        raise ConfigError(f"commands must be {list(ARGALL_COMMANDS)} in this order", path)
    tables: dict[str, np.ndarray] = {}
    for subject, rows in dict(doc.get("subjects", {})).items():
        try:
            table = np.asarray(rows, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"subject {subject!r}: the table is not numeric", path) from None
        if table.shape != (4, 4) or not np.all(np.isfinite(table)) or (table < 0).any() \
                or not np.allclose(table.sum(axis=1), 1.0, atol=1e-6):
            raise ConfigError(f"subject {subject!r}: need 4 rows of 4 probabilities each summing to 1", path)
        tables[str(subject)] = table
    if not tables:
        raise ConfigError("no subjects in the confusion file", path)
    return tables


def write_confusion(path: str | Path, tables: dict[str, np.ndarray], *, force: bool = False) -> Path:
    """Write per-subject tables (e.g. from `peers.confusion_from_prompts`) as ``sa-confusion/1`` JSON."""
    doc = {"format": CONFUSION_FORMAT, "commands": list(ARGALL_COMMANDS),
           "subjects": {str(k): np.asarray(v, dtype=np.float64).tolist() for k, v in tables.items()}}
    return write_json(path, doc, force=force)


def confusion_for(trials: Sequence[Any], tables: dict[str, np.ndarray] | None,
                  default: np.ndarray) -> tuple[np.ndarray | None, list[str]]:
    """(B, 4, 4) table per trial from its subject (`default` for subjects without one), and warnings.

    Returns (None, []) without tables (argall-bayes then uses its config).
    """
    if tables is None:
        return None, []
    out = np.broadcast_to(np.asarray(default, dtype=np.float64), (len(trials), 4, 4)).copy()
    missing: list[str] = []
    for i, tr in enumerate(trials):
        subj = str(tr.info.subject)
        if subj in tables:
            out[i] = tables[subj]
        elif subj not in missing:
            missing.append(subj)
    return out, [f"no confusion table for subject {s!r}: argall-bayes uses the config's table" for s in missing]


DEFAULT_LABELS = (("Soft Puff", "soft_puff"), ("Soft Sip", "soft_sip"), ("Hard Sip", "hard_sip"),
                  ("Hard Puff", "hard_puff"))


@dataclass(frozen=True)
class CalibrationConfig:
    """Where a calibration recording keeps its prompts and registered commands (TOML ``[confusion]``).

    Attributes:
        prompt_topic: topic of the prompts.
        prompt_field: dotted field of a prompt message holding the prompted label.
        registered_topic: topic of the interface's registered commands.
        registered_field: dotted field holding the registered label.
        labels: (label in the recording, command) pairs; commands are `ARGALL_COMMANDS`. Other labels
            (blank prompts, "Zero", dead-band) are not commands.
        smoothing: pseudo-count per table cell (`confusion_from_prompts`).
    """

    section: ClassVar[str] = "confusion"  # its table in a TOML config (sa_cli.config.build_config)

    prompt_topic: str = "/command_prompt"
    prompt_field: str = "command"
    registered_topic: str = "/joy_sip_puff"
    registered_field: str = "header.frame_id"
    labels: tuple[tuple[str, str], ...] = field(default=DEFAULT_LABELS)
    smoothing: float = 1.0

    def validate(self) -> None:
        """Raises ConfigError on labels outside `ARGALL_COMMANDS` or a negative smoothing."""
        bad = [c for _, c in self.labels if c not in ARGALL_COMMANDS]
        if bad:
            raise ConfigError(f"confusion.labels map to unknown command(s) {bad}; use {list(ARGALL_COMMANDS)}")
        if self.smoothing < 0:
            raise ConfigError("confusion.smoothing must be >= 0")


def _field(msg: Any, dotted: str) -> str:
    value = msg
    for part in dotted.split("."):
        value = getattr(value, part)
    return str(value).strip().strip("\"'")


def session_pairs(path: str | Path, cfg: CalibrationConfig) -> tuple[list[str], list[str]]:
    """(prompted, registered) command per prompt of one calibration recording.

    Raises:
        LogFormatError: unreadable recording, or no prompts / no registered labels on the topics.
    """
    names = dict(cfg.labels)
    prompts: list[tuple[int, str]] = []
    registered: list[tuple[int, str]] = []
    with read_messages(path, topics=[cfg.prompt_topic, cfg.registered_topic]) as reader:
        for m in reader:
            try:
                if m.topic == cfg.prompt_topic:
                    prompts.append((m.log_time_ns, _field(m.msg, cfg.prompt_field)))
                elif m.topic == cfg.registered_topic:
                    registered.append((m.log_time_ns, _field(m.msg, cfg.registered_field)))
            except AttributeError:
                field_name = cfg.prompt_field if m.topic == cfg.prompt_topic else cfg.registered_field
                raise LogFormatError(f"{m.topic} messages have no field {field_name!r}", path) from None
    if not any(label in names for _, label in prompts):
        raise LogFormatError(f"no command prompts on {cfg.prompt_topic}", path)
    if not registered:
        raise LogFormatError(f"no registered commands on {cfg.registered_topic}", path)
    times = np.array([t for t, _ in registered], dtype=np.int64)
    order = np.argsort(times, kind="stable")
    times = times[order]
    labels = [registered[i][1] for i in order]
    prompts.sort(key=lambda p: p[0])
    intended, measured = [], []
    ends = [t for t, _ in prompts[1:]] + [np.iinfo(np.int64).max]
    for (start, label), end in zip(prompts, ends, strict=True):
        if label not in names:
            continue
        lo, hi = np.searchsorted(times, start, "left"), np.searchsorted(times, end, "left")
        window = Counter(names[lab] for lab in labels[lo:hi] if lab in names)
        intended.append(names[label])
        # most frequent; max() keeps the first of equals and a Counter keeps first-seen order, so a tie
        # goes to the command registered first in the window
        measured.append(max(window, key=window.__getitem__) if window else "none")
    return intended, measured


@dataclass
class ConfusionResult:
    """Tables per subject, the prompts counted, and recordings that failed."""

    out: Path
    tables: dict[str, np.ndarray]
    prompts: dict[str, int]
    failures: list[tuple[str, str]]


def confusion_tables(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    subjects: Sequence[str] | None = None,
    cfg: CalibrationConfig | None = None,
    force: bool = False,
    on_progress: Progress | None = None,
) -> ConfusionResult:
    """Estimate each subject's table from calibration recordings and write ``sa-confusion/1`` JSON.

    Args:
        paths: calibration recordings.
        out: the JSON to write.
        subjects: subject of each recording (default: the recording's file stem); recordings of the
            same subject are pooled.
        cfg: topics, fields, labels, smoothing.
        force: overwrite `out`.

    Returns:
        The tables, prompt counts per subject and failures (recordings that could not be used).

    Raises:
        ConfigError: `subjects` does not match `paths`; no recording could be used.
        OutputExistsError: `out` exists without `force`.
    """
    cfg = cfg or CalibrationConfig()
    cfg.validate()
    out = check_writable(out, force)
    if subjects is not None and len(subjects) not in (1, len(paths)):
        raise ConfigError(f"give one --subject, or one per recording ({len(paths)}), not {len(subjects)}")
    pairs: dict[str, tuple[list[str], list[str]]] = {}
    failures: list[tuple[str, str]] = []
    for k, path in enumerate(paths):
        subject = (subjects[0] if len(subjects) == 1 else subjects[k]) if subjects else Path(path).stem
        try:
            intended, measured = session_pairs(path, cfg)
        except SaError as exc:
            failures.append((str(path), exc.message))
        else:
            got = pairs.setdefault(subject, ([], []))
            got[0].extend(intended)
            got[1].extend(measured)
        if on_progress:
            on_progress(1)
    if not pairs:
        detail = "; ".join(f"{p}: {m}" for p, m in failures[:3])
        raise ConfigError(f"no calibration recording could be used: {detail}")
    tables = {s: confusion_from_prompts(i, m, cfg.smoothing) for s, (i, m) in pairs.items()}
    write_confusion(out, tables, force=force)
    return ConfusionResult(out, tables, {s: len(i) for s, (i, _) in pairs.items()}, failures)
