"""The study description (``study.toml``, docs/studies.md), validated once into frozen dataclasses.

Every table of the file maps onto one dataclass; unknown keys, wrong types and references to things
that do not exist (a factor that is no field of the session pattern, a metric that needs a
configuration table none was given for, an unknown metric kind) raise :class:`ConfigError` naming the
file, the dotted key and what was expected. The JSON schema ``data/schemas/study.schema.json``
describes the same structure for editors and other tools (tests check the two agree on the shipped
study files).
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from sa_cli.config import from_dict, load_toml
from sa_cli.errors import ConfigError
from sa_cli.stats.questionnaire import TLX_LABELS, TLX_SCALES

#: The metric kinds a study file can use (docs/studies.md, "Metrics").
METRIC_KINDS = ("duration", "count", "final", "distance", "predicate")
#: Comparison operators of predicate conditions.
OPS = ("<", "<=", ">", ">=", "==", "!=")
_FIELD_RE = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")


def _build(cls: type, data: Any, where: str) -> Any:
    """``config.from_dict`` with an unknown-key message that lists what was expected."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a table, got {data!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        raise ConfigError(f"unknown key {where + '.' if where else ''}{unknown[0]} "
                          f"(expected one of: {', '.join(names)})")
    return from_dict(cls, data, where)


def _str_map(value: Any, where: str) -> dict[str, str]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a table of strings, got {value!r}")
    out = {}
    for k, v in value.items():
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise ConfigError(f"{where}.{k}: expected a string, got {v!r}")
        out[str(k)] = str(v)
    return out


# ----------------------------------------------------------------------------------------------
# sections


@dataclass(frozen=True)
class StudyInfo:
    """``[study]``: a name, a title for the report, and the data root (relative to the study file)."""

    name: str = "study"
    title: str = ""
    root: str = "."
    citation: str = ""


@dataclass(frozen=True)
class SessionsSpec:
    """``[sessions]``: which paths under the root are session recordings and what their names say.

    Attributes:
        glob: paths under the root (files or folders) that are recordings, e.g. ``"sessions/*"``.
        pattern: the path relative to the root with named fields, e.g.
            ``"sessions/{subject}_{condition}_assistance_{block}"``; ``*`` matches anything within one name.
        values: per field, a map from the value in the path to the level name (unmapped values are a
            problem of that session).
    """

    glob: str = "*"
    pattern: str = ""
    values: dict[str, dict[str, str]] = field(default_factory=dict)

    def validate(self) -> None:
        if not self.pattern:
            raise ConfigError("sessions.pattern: expected a path pattern with named fields, e.g. "
                              "\"{subject}_{condition}.mcap\"")
        fields = self.fields
        if len(set(fields)) != len(fields):
            raise ConfigError(f"sessions.pattern: a field appears twice in {self.pattern!r}")
        for name, m in self.values.items():
            if name not in fields:
                raise ConfigError(f"sessions.values.{name}: not a field of sessions.pattern "
                                  f"(expected one of: {', '.join(fields)})")
            _str_map(m, f"sessions.values.{name}")

    @property
    def fields(self) -> list[str]:
        """The named fields of the pattern, in order."""
        return _FIELD_RE.findall(self.pattern)

    def regex(self) -> re.Pattern[str]:
        """The pattern as a regular expression over the posix path relative to the root."""
        out, pos = [], 0
        for m in _FIELD_RE.finditer(self.pattern):
            out.append(_literal(self.pattern[pos:m.start()]))
            out.append(f"(?P<{m.group(1)}>[^/]+?)")
            pos = m.end()
        out.append(_literal(self.pattern[pos:]))
        return re.compile("".join(out))


def _literal(text: str) -> str:
    return re.escape(text).replace("\\*", "[^/]*")


@dataclass(frozen=True)
class TrialFactor:
    """A factor read from the recording (``[trials.factors.NAME]``): the value of ``field`` on ``topic`` on the
    last message at or before the trial's start (else the first one inside the trial), mapped by ``values``."""

    topic: str = ""
    field: str = ""
    values: dict[str, str] = dataclasses.field(default_factory=dict)

    def validate(self) -> None:
        if not self.topic or not self.field:
            raise ConfigError("trials.factors: expected a topic and a field for each factor")


@dataclass(frozen=True)
class TrialsSpec:
    """``[trials]``: how a session splits into trials and where each trial's configuration comes from.

    Attributes:
        split: ``recording`` (the whole recording is one trial), ``markers`` (start / end messages on
            ``marker_topic``) or ``table`` (windows from the CSV ``windows``).
        marker_topic, marker_field: the topic and field holding the marker strings.
        start, end: the values that open and close a trial.
        restart: a value that discards the open start (the trial is begun again); empty: none.
        windows: CSV with columns ``session`` (path relative to the root), ``start_s``, ``end_s`` (seconds
            after the recording's first message) and optionally ``trial_id``.
        id_topic, id_field: the trial configuration id from a topic: the i-th value for the i-th trial
            (``id_match = "order"``) or the last value at or before the trial's start (``"before_start"``).
        id_from_path: or the id is this field of ``sessions.pattern``.
        configs: the configuration table, JSON (an object keyed by id) or CSV (``config_key`` column).
        factors: design factors read from the recording per trial (:class:`TrialFactor`), for what the
            path does not say (e.g. an assistance level recorded in a topic).
    """

    split: Literal["recording", "markers", "table"] = "recording"
    marker_topic: str = ""
    marker_field: str = "data"
    start: str = "start"
    end: str = "end"
    restart: str = ""
    windows: str = ""
    id_topic: str = ""
    id_field: str = "data"
    id_match: Literal["order", "before_start"] = "order"
    id_from_path: str = ""
    configs: str = ""
    config_key: str = "id"
    factors: dict[str, TrialFactor] = field(default_factory=dict)

    def validate(self) -> None:
        if self.split == "markers" and not self.marker_topic:
            raise ConfigError("trials.marker_topic: expected the topic of the start/end markers (split = \"markers\")")
        if self.split == "table" and not self.windows:
            raise ConfigError("trials.windows: expected a CSV of trial windows (split = \"table\")")
        if self.id_topic and self.id_from_path:
            raise ConfigError("trials.id_topic and trials.id_from_path: expected one source of trial ids, not both")
        if self.configs and not (self.id_topic or self.id_from_path or self.split == "table"):
            raise ConfigError("trials.configs: a configuration table needs trial ids (trials.id_topic or "
                              "trials.id_from_path)")


@dataclass(frozen=True)
class Condition:
    """One condition of a predicate: ``metric op value`` (e.g. ``final_distance <= 0.1``)."""

    metric: str = ""
    op: Literal["<", "<=", ">", ">=", "==", "!="] = "<="
    value: float = 0.0


@dataclass(frozen=True)
class _MetricBase:
    only_if: str = ""
    test: bool = True
    description: str = ""
    unit: str = ""


@dataclass(frozen=True)
class DurationMetric(_MetricBase):
    """``kind = "duration"``: end − start of the trial window, in seconds."""

    kind: Literal["duration"] = "duration"


@dataclass(frozen=True)
class CountMetric(_MetricBase):
    """``kind = "count"``: messages on ``topic`` inside the trial window whose ``field`` equals ``equals``
    (all messages when no field is given). ``if_missing`` says what a session without the topic gives."""

    kind: Literal["count"] = "count"
    topic: str = ""
    field: str = ""
    equals: bool | float | str | None = None
    if_missing: Literal["error", "zero", "nan"] = "error"


@dataclass(frozen=True)
class FinalMetric(_MetricBase):
    """``kind = "final"``: the value of ``field`` on the last message of ``topic`` in the trial window
    (``index`` picks an element of an array field)."""

    kind: Literal["final"] = "final"
    topic: str = ""
    field: str = ""
    index: int | None = None
    if_missing: Literal["error", "nan"] = "error"


@dataclass(frozen=True)
class DistanceMetric(_MetricBase):
    """``kind = "distance"``: distance of the position ``field`` (an array field, or several scalar fields
    in ``fields``) on the last message of ``topic`` in the window to the configuration's ``to`` field."""

    kind: Literal["distance"] = "distance"
    topic: str = ""
    field: str = ""
    fields: tuple[str, ...] = ()
    to: str = ""
    norm: Literal["manhattan", "euclidean"] = "euclidean"
    if_missing: Literal["error", "nan"] = "error"


@dataclass(frozen=True)
class PredicateMetric(_MetricBase):
    """``kind = "predicate"``: 1 when every condition in ``all`` (and at least one in ``any``, if given)
    holds, else 0; NaN when a metric it uses is NaN."""

    kind: Literal["predicate"] = "predicate"
    all: tuple[Condition, ...] = ()
    any: tuple[Condition, ...] = ()


Metric = DurationMetric | CountMetric | FinalMetric | DistanceMetric | PredicateMetric
_KIND_CLASS: dict[str, type] = {"duration": DurationMetric, "count": CountMetric, "final": FinalMetric,
                                "distance": DistanceMetric, "predicate": PredicateMetric}


@dataclass(frozen=True)
class DesignSpec:
    """``[design]``: the factors and how trials become one value per subject × cell.

    Attributes:
        subject: the session field naming the subject.
        within: within-subject factors (fields of ``sessions.pattern``), the first is the one reported.
        between: between-subject factors (at most one).
        block: the field numbering repeated blocks ("" = none).
        block_as: ``average`` (blocks and trials averaged into one value per subject × cell) or
            ``factor`` (the block is a second within factor).
        levels: the order of each factor's levels (figures, tables, post-hoc pairs); unlisted levels
            are a problem of their session.
        aggregate: ``mean`` or ``median`` of the trials of a subject × cell (NaN trials left out).
        missing_cells: ``listwise`` (a subject missing a cell is removed from the tests, and named) or
            ``mixedlm`` (a linear mixed model on every trial instead of the ANOVA).
    """

    subject: str = "subject"
    within: tuple[str, ...] = ()
    between: tuple[str, ...] = ()
    block: str = ""
    block_as: Literal["average", "factor"] = "average"
    levels: dict[str, list[str]] = field(default_factory=dict)
    aggregate: Literal["mean", "median"] = "mean"
    missing_cells: Literal["listwise", "mixedlm"] = "listwise"

    def validate(self) -> None:
        if not self.within:
            raise ConfigError("design.within: expected at least one within-subject factor")
        if len(self.between) > 1:
            raise ConfigError("design.between: expected at most one between-subject factor")
        if self.block_as == "factor" and not self.block:
            raise ConfigError("design.block: expected the block field (block_as = \"factor\")")
        if self.block_as == "factor" and (self.between or len(self.within) > 1):
            raise ConfigError("design.block_as: \"factor\" expected with exactly one within factor and no between "
                              "factor (the ANOVA takes two within factors, or one within and one between)")
        if len(self.within) > 2 or (self.between and len(self.within) > 1):
            raise ConfigError("design.within: expected one or two within factors (one when a between factor is "
                              "given)")
        for name, lv in self.levels.items():
            if not isinstance(lv, list) or not all(isinstance(v, (str, int)) and not isinstance(v, bool) for v in lv):
                raise ConfigError(f"design.levels.{name}: expected a list of level names, got {lv!r}")

    @property
    def factors(self) -> list[str]:
        """Every factor column of the trial table: within, between, then the block."""
        return [*self.within, *self.between, *([self.block] if self.block else [])]

    @property
    def test_within(self) -> list[str]:
        """The within factors of the tests (with the block when it is a factor)."""
        return [*self.within, *([self.block] if self.block_as == "factor" else [])]


@dataclass(frozen=True)
class TestsSpec:
    """``[tests]``: which tests run per metric."""

    anova: bool = True
    posthoc: Literal["holm", "bonferroni", "none"] = "holm"
    nonparametric: bool = True
    min_n: int = 5

    def validate(self) -> None:
        if self.min_n < 2:
            raise ConfigError(f"tests.min_n: expected an integer ≥ 2, got {self.min_n}")


@dataclass(frozen=True)
class QFactor:
    """How one design factor is read from a questionnaire column (with an optional value map)."""

    column: str = ""
    values: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class TlxSpec:
    """``[questionnaire.tlx]``: NASA-TLX ratings (0–100) and the 15 pairwise comparisons.

    Attributes:
        ratings: column of each subscale's rating, keyed by :data:`TLX_SCALES`.
        pairs: the 15 comparison columns; each answer names one subscale (its text up to the first line
            break, matched to ``labels``). Which two subscales a column compares is read from the answers.
        labels: how answers name the subscales (default :data:`TLX_LABELS`).
        empty: an empty rating is ``missing`` (TLX NaN for that response) or ``zero``.
    """

    ratings: dict[str, str] = field(default_factory=dict)
    pairs: tuple[str, ...] = ()
    labels: dict[str, str] = field(default_factory=lambda: dict(TLX_LABELS))
    empty: Literal["missing", "zero"] = "missing"

    def validate(self) -> None:
        got = set(self.ratings)
        if got != set(TLX_SCALES):
            raise ConfigError(f"questionnaire.tlx.ratings: expected one column for each of {', '.join(TLX_SCALES)} "
                              f"(missing: {', '.join(sorted(set(TLX_SCALES) - got)) or 'none'}; "
                              f"unknown: {', '.join(sorted(got - set(TLX_SCALES))) or 'none'})")
        if self.pairs and len(self.pairs) != 15:
            raise ConfigError(f"questionnaire.tlx.pairs: expected the 15 pairwise-comparison columns, got "
                              f"{len(self.pairs)}")
        if set(self.labels) != set(TLX_SCALES):
            raise ConfigError(f"questionnaire.tlx.labels: expected a label for each of {', '.join(TLX_SCALES)}")


@dataclass(frozen=True)
class LikertSpec:
    """``[questionnaire.likert]``: items answered on one ordered scale (first entry = 1)."""

    items: tuple[str, ...] = ()
    scale: tuple[str, ...] = ()

    def validate(self) -> None:
        if self.items and len(self.scale) < 2:
            raise ConfigError("questionnaire.likert.scale: expected the ordered answer labels (at least two)")


@dataclass(frozen=True)
class QuestionnaireSpec:
    """``[questionnaire]``: a Qualtrics export (three header rows) or a plain CSV, mapped to the design."""

    file: str = ""
    format: Literal["qualtrics", "csv"] = "qualtrics"
    subject: str = ""
    factors: dict[str, QFactor] = field(default_factory=dict)
    tlx: TlxSpec | None = None
    likert: LikertSpec | None = None

    def validate(self) -> None:
        if not self.file:
            raise ConfigError("questionnaire.file: expected the questionnaire CSV (relative to the root)")
        if not self.subject:
            raise ConfigError("questionnaire.subject: expected the column holding the subject id")


@dataclass(frozen=True)
class Study:
    """A validated study description.

    Attributes:
        path: the study file.
        root: the data root (the file's ``study.root`` relative to the file, or ``--root``).
    """

    path: Path
    root: Path
    info: StudyInfo
    sessions: SessionsSpec
    trials: TrialsSpec
    metrics: dict[str, Metric]
    design: DesignSpec
    tests: TestsSpec
    questionnaire: QuestionnaireSpec | None = None

    @property
    def metric_names(self) -> list[str]:
        return list(self.metrics)

    @property
    def tested_metrics(self) -> list[str]:
        """Metrics the tests run on (``test = true``)."""
        return [n for n, m in self.metrics.items() if m.test]

    def as_dict(self) -> dict[str, Any]:
        """The effective description (for the manifest)."""
        return {"path": str(self.path), "root": str(self.root), "study": dataclasses.asdict(self.info),
                "sessions": dataclasses.asdict(self.sessions), "trials": dataclasses.asdict(self.trials),
                "metrics": {k: dataclasses.asdict(v) for k, v in self.metrics.items()},
                "design": dataclasses.asdict(self.design), "tests": dataclasses.asdict(self.tests),
                "questionnaire": dataclasses.asdict(self.questionnaire) if self.questionnaire else None}


_SECTIONS = ("study", "sessions", "trials", "metrics", "design", "tests", "questionnaire")


def _metric(name: str, data: Any) -> Metric:
    where = f"metrics.{name}"
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise ConfigError(f"{where}: expected a metric name of letters, digits and _ (it becomes a column)")
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a table with a kind, got {data!r}")
    kind = data.get("kind")
    if kind not in _KIND_CLASS:
        raise ConfigError(f"{where}.kind: metric {name!r} needs kind {kind!r}, which no built-in kind offers "
                          f"(expected one of: {', '.join(METRIC_KINDS)}; docs/studies.md shows how they compose)")
    data = dict(data)
    for key in ("all", "any"):
        if key in data:
            conds = data[key]
            if not isinstance(conds, list):
                raise ConfigError(f"{where}.{key}: expected a list of {{metric, op, value}} tables")
            for i, c in enumerate(conds):
                _build(Condition, c, f"{where}.{key}[{i}]")  # checks keys and types; from_dict builds it below
    return _build(_KIND_CLASS[kind], data, where)


def parse_study(raw: Mapping[str, Any], path: Path, root: Path | None = None) -> Study:
    """Validate a parsed study file into a :class:`Study` (see :func:`load_study`).

    Raises:
        ConfigError: an unknown key, a wrong type, an inconsistent reference (message without the path).
    """
    unknown = [k for k in raw if k not in _SECTIONS]
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]} (expected one of: {', '.join(_SECTIONS)})")
    info = _build(StudyInfo, raw.get("study", {}), "study")
    sessions = _build(SessionsSpec, raw.get("sessions", {}), "sessions")
    traw = raw.get("trials", {})
    if isinstance(traw, Mapping) and "factors" in traw:
        facs = traw["factors"]
        if not isinstance(facs, Mapping):
            raise ConfigError("trials.factors: expected a table of {topic, field, values} per factor")
        traw = {**traw, "factors": {k: _build(TrialFactor, v, f"trials.factors.{k}") for k, v in facs.items()}}
        for k in traw["factors"]:
            if k in sessions.fields:
                raise ConfigError(f"trials.factors.{k}: already a field of sessions.pattern")
    trials = _build(TrialsSpec, traw, "trials")
    metrics_raw = raw.get("metrics", {})
    if not isinstance(metrics_raw, Mapping) or not metrics_raw:
        raise ConfigError("metrics: expected at least one [metrics.NAME] table")
    metrics = {name: _metric(name, m) for name, m in metrics_raw.items()}
    design = _build(DesignSpec, raw.get("design", {}), "design")
    tests = _build(TestsSpec, raw.get("tests", {}), "tests")
    questionnaire = None
    if "questionnaire" in raw:
        q = dict(raw["questionnaire"]) if isinstance(raw["questionnaire"], Mapping) else raw["questionnaire"]
        if isinstance(q, dict):
            facs = q.get("factors", {})
            if not isinstance(facs, Mapping):
                raise ConfigError("questionnaire.factors: expected a table of {column, values} per factor")
            q["factors"] = {k: _build(QFactor, v, f"questionnaire.factors.{k}") for k, v in facs.items()}
            for key, cls in (("tlx", TlxSpec), ("likert", LikertSpec)):
                if key in q:
                    _build(cls, q[key], f"questionnaire.{key}")  # checks keys; from_dict builds it below
        questionnaire = _build(QuestionnaireSpec, q, "questionnaire")
    _cross_check(sessions, trials, metrics, design, questionnaire)
    base = path.parent
    eff_root = Path(os.path.abspath(Path(root) if root is not None else (base / info.root)))
    return Study(path=path, root=eff_root, info=info, sessions=sessions, trials=trials, metrics=metrics,
                 design=design, tests=tests, questionnaire=questionnaire)


def _cross_check(sessions: SessionsSpec, trials: TrialsSpec, metrics: dict[str, Metric], design: DesignSpec,
                 questionnaire: QuestionnaireSpec | None) -> None:
    fields = [*sessions.fields, *trials.factors]
    if design.subject not in fields:
        raise ConfigError(f"design.subject: {design.subject!r} is not a field of sessions.pattern or trials.factors "
                          f"(expected one of: {', '.join(fields)})")
    for key, names in (("within", design.within), ("between", design.between),
                       ("block", (design.block,) if design.block else ())):
        for f in names:
            if f not in fields:
                raise ConfigError(f"design.{key}: {f!r} is not a field of sessions.pattern or trials.factors "
                                  f"(expected one of: {', '.join(fields)})")
            if f == design.subject:
                raise ConfigError(f"design.{key}: {f!r} is the subject field")
    for name in design.levels:
        if name not in design.factors:
            raise ConfigError(f"design.levels.{name}: not a factor of the design "
                              f"(expected one of: {', '.join(design.factors)})")
    if trials.id_from_path and trials.id_from_path not in sessions.fields:
        raise ConfigError(f"trials.id_from_path: {trials.id_from_path!r} is not a field of sessions.pattern "
                          f"(expected one of: {', '.join(fields)})")
    reserved = {"subject", "trial", "trial_id", "session", *design.factors}
    metric_names = list(metrics)
    for name, m in metrics.items():
        where = f"metrics.{name}"
        if name in reserved:
            raise ConfigError(f"{where}: the name is taken by a column of the trial table "
                              f"({', '.join(sorted(reserved))})")
        if isinstance(m, (CountMetric, FinalMetric, DistanceMetric)) and not m.topic:
            raise ConfigError(f"{where}.topic: metric {name!r} (kind {m.kind!r}) expected a topic")
        if isinstance(m, FinalMetric) and not m.field:
            raise ConfigError(f"{where}.field: metric {name!r} (kind 'final') expected a field")
        if isinstance(m, CountMetric) and m.equals is not None and not m.field:
            raise ConfigError(f"{where}.field: metric {name!r} compares a value (equals) but names no field")
        if isinstance(m, DistanceMetric):
            if bool(m.field) == bool(m.fields):
                raise ConfigError(f"{where}: metric {name!r} (kind 'distance') expected either field (an array "
                                  "field) or fields (scalar fields), not both or neither")
            if not m.to:
                raise ConfigError(f"{where}.to: metric {name!r} expected the configuration field to measure to")
            if not trials.configs:
                raise ConfigError(f"{where}: metric {name!r} measures to the configuration field {m.to!r}, but no "
                                  "configuration table is given (trials.configs)")
        if isinstance(m, PredicateMetric):
            if not (m.all or m.any):
                raise ConfigError(f"{where}: metric {name!r} (kind 'predicate') expected conditions in all or any")
            for c in (*m.all, *m.any):
                if c.metric not in metrics:
                    raise ConfigError(f"{where}: condition on unknown metric {c.metric!r} "
                                      f"(expected one of: {', '.join(metric_names)})")
        if m.only_if:
            if m.only_if not in metrics:
                raise ConfigError(f"{where}.only_if: unknown metric {m.only_if!r} "
                                  f"(expected one of: {', '.join(metric_names)})")
            if not isinstance(metrics[m.only_if], PredicateMetric):
                raise ConfigError(f"{where}.only_if: {m.only_if!r} is not a predicate (kind 'predicate')")
    evaluation_order(metrics)  # raises on cycles
    if questionnaire is not None:
        for f in questionnaire.factors:
            if f not in design.factors:
                raise ConfigError(f"questionnaire.factors.{f}: not a factor of the design "
                                  f"(expected one of: {', '.join(design.factors)})")
        for f in design.factors:
            if f not in questionnaire.factors and f != design.block:
                raise ConfigError(f"questionnaire.factors: expected a column for the design factor {f!r}")


def _deps(m: Metric) -> list[str]:
    deps = [c.metric for c in (*m.all, *m.any)] if isinstance(m, PredicateMetric) else []
    return deps + ([m.only_if] if m.only_if else [])


def evaluation_order(metrics: Mapping[str, Metric]) -> list[str]:
    """Metric names in an order where every metric comes after those it uses.

    Raises:
        ConfigError: metrics that use each other in a cycle.
    """
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(name: str, chain: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            raise ConfigError(f"metrics.{name}: metrics use each other in a cycle ({' → '.join([*chain, name])})")
        state[name] = 1
        for d in _deps(metrics[name]):
            visit(d, [*chain, name])
        state[name] = 2
        order.append(name)

    for name in metrics:
        visit(name, [])
    return order


def load_study(path: str | Path, root: str | Path | None = None) -> Study:
    """Read and validate a study file.

    Args:
        path: the ``study.toml``.
        root: overrides the file's ``study.root`` (``--root``).

    Returns:
        The validated :class:`Study`.

    Raises:
        ConfigError: one line naming the file, the key and what was expected.
    """
    path = Path(path)
    raw = load_toml(path, "study file")
    try:
        return parse_study(raw, path, None if root is None else Path(root))
    except ConfigError as exc:
        raise ConfigError(exc.message, path) from None


def metric_class(kind: str) -> type:
    """The dataclass of a metric kind (for documentation and the schema test)."""
    return _KIND_CLASS[kind]
