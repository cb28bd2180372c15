"""Control interfaces: mode layouts as data, mode projection, and the Sip-N-Puff pressure classifier.

A *layout* is the list of control modes of an interface; each mode is a boolean mask over the seven
degrees of freedom ``DOFS = (vx, vy, vz, wx, wy, wz, gripper)`` that the user commands while that mode is
active (DESIGN §3 "Interfaces"). The built-in layouts are also stored as data in
``data/interfaces/*.toml`` (a test checks that both agree); `Layout.from_mapping` parses that form, so a
lab can describe its own interface without code.

The Sip-N-Puff classifier maps a pressure reading p (sip > 0, puff < 0, as in the real argallab
calibration bag) to one of none / soft / dead-band / hard, with per-user thresholds:
``|p| <= epsilon`` none, ``epsilon < |p| <= soft`` soft (move along the mode axis), ``soft < |p| < hard``
dead-band (ignored), ``|p| >= hard`` hard (switch mode).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.data import BoolArray, FloatArray, IntArray, JsonDict, StrArray
from sa_cli.errors import ConfigError

DOFS: tuple[str, ...] = ("vx", "vy", "vz", "wx", "wy", "wz", "gripper")
"""The seven commandable degrees of freedom, in the order of every DoF mask."""

TWIST_DOFS = 6
"""The first six DoFs form the twist u_h = (vx, vy, vz, wx, wy, wz)."""


@dataclass(frozen=True)
class Mode:
    """One control mode: a name and the DoFs it drives (a tuple of names from `DOFS`)."""

    name: str
    dofs: tuple[str, ...]

    @property
    def mask(self) -> BoolArray:
        """Boolean mask (7,) over `DOFS`."""
        return np.array([d in self.dofs for d in DOFS], dtype=bool)


@dataclass(frozen=True)
class Layout:
    """The control modes of one interface, in switching order."""

    name: str
    modes: tuple[Mode, ...]

    def __post_init__(self) -> None:
        if not self.modes:
            raise ConfigError(f"layout {self.name!r} has no modes")
        for mode in self.modes:
            unknown = set(mode.dofs) - set(DOFS)
            if unknown:
                raise ConfigError(
                    f"layout {self.name!r}, mode {mode.name!r}: unknown DoF(s) {', '.join(sorted(unknown))}"
                    f" (allowed: {', '.join(DOFS)})"
                )

    @property
    def n_modes(self) -> int:
        return len(self.modes)

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    @property
    def masks(self) -> BoolArray:
        """Boolean (n_modes, 7) table of per-mode DoF masks."""
        return np.stack([m.mask for m in self.modes])

    def twist_mask(self, mode: ArrayLike) -> BoolArray:
        """Per-step boolean mask over the six twist DoFs for mode index/indices `mode`.

        A mode index outside the layout (e.g. -1 for "unknown") gives an all-True mask: nothing is
        known about which DoFs the user could command, so nothing is projected away.

        Args:
            mode: int or integer array of mode indices.

        Returns:
            bool array of shape ``np.shape(mode) + (6,)``.
        """
        m = np.asarray(mode, dtype=np.int64)
        table = np.vstack([self.masks[:, :TWIST_DOFS], np.ones((1, TWIST_DOFS), dtype=bool)])
        idx = np.where((m >= 0) & (m < self.n_modes), m, self.n_modes)
        out: BoolArray = table[idx]
        return out

    @classmethod
    def from_mapping(cls, data: Mapping[str, object], name: str | None = None) -> Layout:
        """Parse the TOML form: ``name = "..."`` and ``[[mode]]`` tables with ``name`` and ``dofs``.

        Raises:
            ConfigError: missing keys, a table or list where another type is due, or unknown DoFs.
        """
        try:
            modes = tuple(_mode(m) for m in _items(data["mode"], "mode"))
            return cls(name=str(data.get("name", name or "")), modes=modes)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"layout {name or data.get('name', '?')!r}: missing or bad key {exc}") from None

    def to_mapping(self) -> JsonDict:
        """The TOML form of this layout (inverse of `from_mapping`)."""
        return {"name": self.name, "mode": [{"name": m.name, "dofs": list(m.dofs)} for m in self.modes]}


def _items(value: object, key: str) -> Sequence[object]:
    """A TOML array (list or tuple), else TypeError naming `key`."""
    if not isinstance(value, list | tuple):
        raise TypeError(key)
    return value


def _mode(table: object) -> Mode:
    """One ``[[mode]]`` table: ``name`` and ``dofs``."""
    if not isinstance(table, Mapping):
        raise TypeError("mode")
    return Mode(str(table["name"]), tuple(str(d) for d in _items(table["dofs"], "dofs")))


def _layout(name: str, modes: Sequence[tuple[str, Sequence[str]]]) -> Layout:
    return Layout(name, tuple(Mode(n, tuple(d)) for n, d in modes))


_ONE_DOF = [("x", ["vx"]), ("y", ["vy"]), ("z", ["vz"]), ("roll", ["wx"]), ("pitch", ["wy"]),
            ("yaw", ["wz"]), ("gripper", ["gripper"])]

MODE_LAYOUTS: dict[str, Layout] = {
    "joystick3": _layout("joystick3", [
        ("translation", ["vx", "vy", "vz"]), ("wrist", ["wx", "wy", "wz"]), ("finger", ["gripper"])]),
    "joystick2": _layout("joystick2", [
        ("xy", ["vx", "vy"]), ("xz", ["vx", "vz"]), ("yaw_pitch", ["wz", "wy"]), ("roll", ["wx"]),
        ("finger", ["gripper"])]),
    "snp": _layout("snp", _ONE_DOF),
    "headarray": _layout("headarray", _ONE_DOF),
}
"""Built-in layouts (DESIGN §3): joystick3 (3 modes), joystick2 (5), snp and headarray (7, one DoF each)."""


def layout(name: str) -> Layout:
    """The built-in layout called `name`.

    Raises:
        ConfigError: unknown layout name.
    """
    try:
        return MODE_LAYOUTS[name]
    except KeyError:
        raise ConfigError(f"unknown interface layout {name!r} (known: {', '.join(MODE_LAYOUTS)})") from None


def project(u: FloatArray, mask: BoolArray) -> FloatArray:
    """Project a command onto the DoFs of the active mode: zero every component outside `mask`.

    Args:
        u: (..., 6) twists (or (..., 7) with the gripper).
        mask: boolean (..., 6) (resp. (..., 7)) DoF mask, broadcastable against `u`.

    Returns:
        float array like `u` with the inactive components set to 0.
    """
    return np.where(mask, u, 0.0)


# ----------------------------------------------------------------------------------------------
# Sip-N-Puff
# ----------------------------------------------------------------------------------------------

SNP_LABELS: tuple[str, ...] = ("none", "soft_sip", "soft_puff", "deadband", "hard_sip", "hard_puff")
"""Integer codes returned by `classify_pressure` index this tuple."""

SNP_SOURCE_LABELS: dict[str, str] = {
    "None": "none", "Soft Sip": "soft_sip", "Soft Puff": "soft_puff", "Hard Sip": "hard_sip",
    "Hard Puff": "hard_puff", "Soft-Hard Sip Deadband": "deadband", "Soft-Hard Puff Deadband": "deadband",
}
"""How the labels of the argallab `/joy_sip_puff` topic map onto `SNP_LABELS`."""


@dataclass(frozen=True)
class SnpThresholds:
    """Per-user Sip-N-Puff thresholds on |p| (same units as the pressure signal), 0 < epsilon < soft < hard.

    Defaults (choice) are the cuts visible in the real argallab calibration bag, whose classifier output
    (`/joy_sip_puff`) puts |p| ≤ 0.0017 in "None", 0.012–0.295 in soft, 0.305–0.49 in the dead-band and
    ≥ 0.50 in hard (normalised pressure in [-1, 1]): epsilon 0.01, soft 0.3, hard 0.5.
    """

    epsilon: float = 0.01
    soft: float = 0.3
    hard: float = 0.5

    def validate(self) -> None:
        """Raises: ConfigError unless 0 <= epsilon < soft < hard."""
        if not (0.0 <= self.epsilon < self.soft < self.hard):
            raise ConfigError(
                f"Sip-N-Puff thresholds must satisfy 0 <= epsilon < soft < hard, got "
                f"{self.epsilon}, {self.soft}, {self.hard}"
            )


def classify_pressure(p: ArrayLike, thresholds: SnpThresholds) -> IntArray:
    """Classify Sip-N-Puff pressure readings (DESIGN §3).

    ``|p| <= epsilon`` → none; ``epsilon < |p| <= soft`` → soft sip (p > 0) / soft puff (p < 0);
    ``soft < |p| < hard`` → dead-band; ``|p| >= hard`` → hard sip / hard puff. Non-finite readings → none.

    Args:
        p: pressure value(s); sip positive, puff negative.
        thresholds: the user's thresholds.

    Returns:
        int array (shape of `p`) of indices into `SNP_LABELS`.
    """
    pa = np.asarray(p, dtype=float)
    a = np.abs(pa)
    sip = pa > 0
    out = np.zeros(pa.shape, dtype=np.int64)
    soft = (a > thresholds.epsilon) & (a <= thresholds.soft)
    dead = (a > thresholds.soft) & (a < thresholds.hard)
    hard = a >= thresholds.hard
    out[soft] = np.where(sip[soft], 1, 2)
    out[dead] = 3
    out[hard] = np.where(sip[hard], 4, 5)
    out[~np.isfinite(pa)] = 0
    return out


def _best_cut(low: FloatArray, high: FloatArray) -> float | None:
    """The threshold c minimising misclassifications of `low` (want <= c) and `high` (want > c).

    Ties between equally good cuts are broken by the widest margin (midpoint of the emptiest gap).
    """
    if low.size == 0 or high.size == 0:
        return None
    values = np.unique(np.concatenate([low, high]))
    # Candidate cuts: midpoints between consecutive distinct values, plus both ends.
    cands = np.concatenate([[values[0] - 1e-12], (values[:-1] + values[1:]) / 2, [values[-1]]])
    low_s, high_s = np.sort(low), np.sort(high)
    errors = (low_s.size - np.searchsorted(low_s, cands, side="right")) + np.searchsorted(
        high_s, cands, side="right"
    )
    best = np.flatnonzero(errors == errors.min())
    # Widest margin among the optimal cuts: the gap between neighbours of each candidate.
    lower = np.concatenate([[values[0]], values[:-1], [values[-1]]])
    upper = np.concatenate([[values[0]], values[1:], [values[-1]]])
    gaps = (upper - lower)[best]
    return float(cands[best[int(np.argmax(gaps))]])


def calibrate_snp(pressure: ArrayLike, prompted_labels: Sequence[str] | StrArray) -> SnpThresholds:
    """Fit a user's Sip-N-Puff thresholds from a prompted calibration session.

    Each pressure sample carries the prompted (or classified) label. On |p| the classes are ordered
    none < soft < dead-band < hard, and each threshold is the cut between the classes on either side
    that misclassifies the fewest samples (widest margin among ties): `epsilon` between none and soft,
    `soft` between soft and dead-band (the largest soft |p| when the session has no dead-band samples),
    `hard` between soft ∪ dead-band and hard. Sip and puff share the thresholds (on |p|).

    Args:
        pressure: (N,) pressure samples (sip > 0, puff < 0).
        prompted_labels: (N,) labels, either `SNP_LABELS` names or the argallab strings
            ("Soft Sip", "Hard Puff", "None", ...). Other labels ("input stopped") are ignored.

    Returns:
        The fitted `SnpThresholds` (validated).

    Raises:
        ConfigError: lengths differ, or the session lacks none, soft or hard samples, or the classes
            overlap so much that no ordered thresholds exist.
    """
    p = np.asarray(pressure, dtype=float)
    labels = np.asarray([SNP_SOURCE_LABELS.get(str(s).strip('"'), str(s).strip('"')) for s in prompted_labels])
    if p.shape[0] != labels.shape[0]:
        raise ConfigError(f"calibration: {p.shape[0]} pressure samples but {labels.shape[0]} labels")
    ok = np.isfinite(p)
    a = np.abs(p[ok])
    labels = labels[ok]
    none = a[labels == "none"]
    soft = a[np.isin(labels, ["soft_sip", "soft_puff"])]
    dead = a[labels == "deadband"]
    hard = a[np.isin(labels, ["hard_sip", "hard_puff"])]
    eps = _best_cut(none, soft)
    hard_cut = _best_cut(np.concatenate([soft, dead]), hard)
    if eps is None or hard_cut is None:
        raise ConfigError("calibration needs 'none', 'soft' and 'hard' samples")
    soft_cut = _best_cut(soft, dead) if dead.size else None
    if soft_cut is None:
        below = soft[soft < hard_cut]
        soft_cut = float(below.max()) if below.size else (eps + hard_cut) / 2
    eps = max(eps, 0.0)
    if not eps < soft_cut < hard_cut:
        raise ConfigError(
            f"calibration: classes overlap (epsilon {eps:g}, soft {soft_cut:g}, hard {hard_cut:g})"
        )
    th = SnpThresholds(epsilon=eps, soft=soft_cut, hard=hard_cut)
    th.validate()
    return th
