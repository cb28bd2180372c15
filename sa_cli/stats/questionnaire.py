"""Questionnaire scores: NASA-TLX (raw and weighted) and Likert items, from a table of text answers.

NASA-TLX (Hart & Staveland 1988): six subscales rated 0–100. The **raw** TLX is the mean of the six
ratings. The **weighted** TLX uses the 15 pairwise comparisons: each comparison column holds the
subscale the respondent chose as the larger contributor to workload; a subscale's weight is the number
of comparisons it won (0–5, the weights sum to 15) and the weighted TLX is Σ weightᵢ·ratingᵢ / 15.

Which two subscales a comparison column compares is not in a Qualtrics export's header text ("Click
the factor that represents the more important contributor..."); it is read from the answers: across
all respondents a column names exactly the two subscales it compares. When a column was answered the
same way by everyone, its pair is the one of the 15 no other column covers. An empty rating is
missing (the TLX of that response is NaN and the response is named) unless ``empty = "zero"``.

Likert items: each answer label maps to its position on the ordered scale (first label = 1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations

import numpy as np
import pandas as pd

from sa_cli.errors import StatsError

#: Subscales of the NASA-TLX (the keys of a study file's ``[questionnaire.tlx.ratings]``).
TLX_SCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
#: How pairwise-comparison answers name each subscale (the text before the first line break).
TLX_LABELS = {"mental": "Mental Demand", "physical": "Physical Demand", "temporal": "Temporal Demand",
              "performance": "Performance", "effort": "Effort", "frustration": "Frustration"}


def _scale_of(answer: pd.Series, labels: Mapping[str, str]) -> pd.Series:
    """The subscale each answer names (its text up to the first line break, case-insensitive); NaN if none."""
    head = answer.fillna("").astype(str).str.split("\n").str[0].str.strip().str.lower()
    lookup = {v.strip().lower(): k for k, v in labels.items()}
    return head.map(lookup)


def tlx_pairs(answers: pd.DataFrame, columns: Sequence[str], labels: Mapping[str, str],
              chosen: Mapping[str, pd.Series] | None = None) -> dict[str, tuple[str, str]]:
    """The two subscales each pairwise-comparison column compares, read from the answers.

    Args:
        answers: the responses (text).
        columns: the 15 comparison columns.
        labels: subscale → the label answers use.
        chosen: the subscale each answer names, per column (computed when not given).

    Returns:
        column → (subscale, subscale), in :data:`TLX_SCALES` order within a pair.

    Raises:
        StatsError: a column names more than two subscales, two columns compare the same pair, or the pairs
            cannot be determined.
    """
    order = {s: i for i, s in enumerate(labels)}
    seen: dict[str, set[str]] = {}
    for col in columns:
        named = set((chosen[col] if chosen is not None else _scale_of(answers[col], labels)).dropna())
        if len(named) > 2:
            raise StatsError(f"TLX comparison {col!r} names {len(named)} subscales ({', '.join(sorted(named))}); "
                             "expected the two it compares")
        seen[col] = named
    pairs: dict[str, tuple[str, str]] = {}
    for col, named in seen.items():
        if len(named) == 2:
            a, b = sorted(named, key=order.__getitem__)
            pairs[col] = (a, b)
    dup = [p for p in set(pairs.values()) if list(pairs.values()).count(p) > 1]
    if dup:
        raise StatsError(f"TLX comparisons {', '.join(c for c, p in pairs.items() if p in dup)} compare the same "
                         f"pair {dup[0]}")
    open_cols = [c for c in columns if c not in pairs]
    left = [p for p in combinations(sorted(labels, key=order.__getitem__), 2) if p not in set(pairs.values())]
    for col in open_cols:
        fits = [p for p in left if seen[col] <= set(p)]
        if len(fits) != 1:
            raise StatsError(f"cannot tell which two subscales TLX comparison {col!r} compares (answered "
                             f"{', '.join(sorted(seen[col])) or 'never'} by everyone; {len(fits)} open pairs fit)")
        pairs[col] = fits[0]
        left.remove(fits[0])
    return {c: pairs[c] for c in columns}


def tlx_scores(answers: pd.DataFrame, ratings: Mapping[str, str], pairs: Sequence[str],
               labels: Mapping[str, str], empty: str = "missing") -> tuple[pd.DataFrame, dict[str, tuple[str, str]],
                                                                          list[str]]:
    """Raw and weighted TLX of every response.

    Args:
        answers: responses (text or numbers), one row each.
        ratings: subscale → rating column (0–100).
        pairs: the 15 comparison columns (empty: no weighted TLX).
        labels: subscale → label used in the comparison answers.
        empty: ``missing`` (an empty rating makes the response's TLX NaN) or ``zero``.

    Returns:
        (table with ``tlx_raw``, ``tlx_weighted``, one column per subscale rating and ``w_<subscale>``
        weights, aligned with ``answers``; the pairs read; notes naming responses with missing values).

    Raises:
        StatsError: unknown subscales, ratings outside 0–100, or undeterminable pairs.
    """
    if set(ratings) != set(TLX_SCALES):
        raise StatsError(f"TLX ratings must name {', '.join(TLX_SCALES)}")
    notes: list[str] = []
    out = pd.DataFrame(index=answers.index)
    for scale, col in ratings.items():
        text = answers[col].astype(str).str.strip()
        val = pd.to_numeric(text.replace("", np.nan), errors="coerce")
        bad = val.isna() & (text != "") & (text.str.lower() != "nan")
        if bad.any():
            raise StatsError(f"TLX rating column {col!r} holds non-numbers: {text[bad].iloc[0]!r}")
        if ((val < 0) | (val > 100)).any():
            raise StatsError(f"TLX rating column {col!r} holds values outside 0–100")
        out[scale] = val.fillna(0.0) if empty == "zero" else val
    missing = out[list(TLX_SCALES)].isna()
    rows_missing = np.flatnonzero(missing.any(axis=1).to_numpy())
    if rows_missing.size:
        listed = "; ".join(f"{i + 1} ({', '.join(ratings[s] for s in TLX_SCALES if missing.iloc[i][s])})"
                           for i in rows_missing)
        notes.append(f"{rows_missing.size} response(s) with empty TLX ratings, their TLX is NaN "
                     f"(empty = \"zero\" would count them as 0): response {listed}")
    out["tlx_raw"] = out[list(TLX_SCALES)].mean(axis=1, skipna=False)
    found: dict[str, tuple[str, str]] = {}
    if pairs:
        chosen = {col: _scale_of(answers[col], labels) for col in pairs}
        found = tlx_pairs(answers, pairs, labels, chosen)
        w = np.zeros((len(answers), len(TLX_SCALES)))
        unanswered = np.zeros(len(answers), bool)
        for col in pairs:
            named = chosen[col].to_numpy(object)
            unanswered |= pd.isna(chosen[col]).to_numpy()
            for scale in found[col]:
                w[:, TLX_SCALES.index(scale)] += named == scale
        weights = pd.DataFrame(w, index=answers.index, columns=list(TLX_SCALES))
        unanswered = pd.Series(unanswered, index=answers.index)
        if unanswered.any():
            notes.append(f"response(s) {', '.join(str(i + 1) for i in np.flatnonzero(unanswered.to_numpy()))}: a "
                         "TLX comparison is unanswered: the weighted TLX is NaN")
        weighted = (weights * out[list(TLX_SCALES)]).sum(axis=1, min_count=6) / 15.0
        weighted[unanswered | missing.any(axis=1)] = np.nan
        out["tlx_weighted"] = weighted
        for s in TLX_SCALES:
            out[f"w_{s}"] = weights[s].where(~unanswered)
    cols = ["tlx_raw", *(["tlx_weighted"] if pairs else []), *TLX_SCALES, *([f"w_{s}" for s in TLX_SCALES]
                                                                           if pairs else [])]
    return out[cols], found, notes


def likert_scores(answers: pd.DataFrame, items: Sequence[str], scale: Sequence[str]) -> tuple[pd.DataFrame, list[str]]:
    """Each item's answer as its position on the ordered ``scale`` (1 = first label).

    Answers are matched case-insensitively after trimming; an empty answer is NaN; an answer not on the
    scale is NaN and named in the notes.

    Returns:
        (table with one column per item, aligned with ``answers``; notes).
    """
    lookup = {str(v).strip().lower(): float(i + 1) for i, v in enumerate(scale)}
    out = pd.DataFrame(index=answers.index)
    notes: list[str] = []
    for item in items:
        text = answers[item].fillna("").astype(str).str.strip()
        val = text.str.lower().map(lookup)
        bad = val.isna() & (text != "")
        for v in sorted(set(text[bad])):
            notes.append(f"{item}: answer {v!r} is not on the scale ({' < '.join(scale)}); left out")
        out[item] = val
    return out, notes
