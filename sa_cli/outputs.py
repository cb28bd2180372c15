"""Writing outputs safely: never overwrite without `force`, write atomically, record a manifest."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sa_cli import __version__
from sa_cli.errors import IncompleteRunError, OutputExistsError, SaError, SchemaError

if TYPE_CHECKING:
    import pandas as pd

PARQUET_SUFFIXES = (".parquet", ".pq")


def check_writable(path: str | Path, force: bool) -> Path:
    """Refuse to overwrite an existing output unless `force`.

    Raises:
        OutputExistsError: `path` exists and `force` is false.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError("exists; pass --force to overwrite", path)
    return path


@contextlib.contextmanager
def atomic_path(path: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside `path`; move it onto `path` when the block succeeds.

    One output of :func:`atomic_paths`: the temporary file keeps the suffix of `path` so writers that
    dispatch on it (pandas, matplotlib) behave; on error it is removed and `path` is untouched; without
    `force` a file that appeared at `path` meanwhile (another run) is not replaced.

    Raises:
        OutputExistsError: `path` exists (or appeared while writing) and not `force`.
    """
    with atomic_paths([path], force) as tmps:
        yield tmps[0]


def stale_temp_files(path: str | Path) -> list[Path]:
    """Hidden temporary files that `atomic_path`/`atomic_paths` writes of `path` left behind (a killed run)."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    name = re.compile(rf"\.{re.escape(path.name)}\.[A-Za-z0-9_]{{8}}{re.escape(path.suffix or '.tmp')}")
    return sorted(p for p in path.parent.iterdir() if name.fullmatch(p.name) and p.is_file())


def _default_mode(path: Path) -> None:
    """mkstemp creates 0600; give the output the mode a plain open() would (0666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_paths(paths: Sequence[str | Path], force: bool = False) -> Iterator[list[Path]]:
    """Yield one temporary path beside each of `paths`; when the block succeeds, move them all into place.

    For outputs that belong together (a table and its goals table): all appear, or none does. Without
    `force` an output that appeared meanwhile (another run) is not replaced, and the ones already moved
    are taken back. With `force`, hidden temporary files an earlier killed run left of these outputs are
    removed first.

    Raises:
        OutputExistsError: an output exists (or appeared while writing) and not `force`.
    """
    outs = [Path(p) for p in paths]
    if force:
        for out in outs:
            for stale in stale_temp_files(out):
                stale.unlink(missing_ok=True)
    for out in outs:
        check_writable(out, force)
    tmps: list[Path] = []
    try:
        for out in outs:
            out.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix or ".tmp", dir=out.parent)
            os.close(fd)
            tmps.append(Path(tmp_name))
        yield list(tmps)
        moved: list[Path] = []
        try:
            for tmp, out in zip(tmps, outs, strict=True):
                if tmp.is_file():
                    _default_mode(tmp)
                if force:
                    os.replace(tmp, out)
                else:
                    try:
                        os.link(tmp, out)  # fails if `out` exists: no window for another run's file
                    except FileExistsError:
                        raise OutputExistsError(
                            "appeared while this output was being written (another run?); not replaced", out
                        ) from None
                    except OSError:  # a file system without hard links: check, then rename
                        if out.exists():
                            raise OutputExistsError(
                                "appeared while this output was being written (another run?); not replaced", out
                            ) from None
                        os.replace(tmp, out)
                moved.append(out)
        except BaseException:
            for out in moved:
                out.unlink(missing_ok=True)
            raise
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str, force: bool = False) -> Path:
    """Atomically write a text file."""
    with atomic_path(path, force) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, obj: Any, force: bool = False) -> Path:
    """Atomically write `obj` as indented JSON (dataclasses and numpy scalars are converted)."""
    return write_text(path, json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n", force)


def write_table(df: Any, path: str | Path, force: bool = False) -> Path:
    """Atomically write a pandas DataFrame as CSV or Parquet, chosen by the suffix of `path`."""
    path = Path(path)
    with atomic_path(path, force) as tmp:
        if path.suffix == ".parquet":
            df.to_parquet(tmp, index=False)
        elif path.suffix == ".csv":
            df.to_csv(tmp, index=False)
        else:
            raise ValueError(f"unsupported table suffix {path.suffix!r}")
    return path


def read_table(path: str | Path, *, error: type[SaError] = SchemaError, what: str = "table",
               missing: str = "", columns: Sequence[str] = (), allow_empty: bool = False,
               **csv_options: Any) -> pd.DataFrame:
    """Read a table written by `write_table` (or by the user) into a pandas DataFrame, by the suffix of `path`.

    ``.parquet``/``.pq`` is Parquet, ``.tsv`` tab-separated, anything else CSV; `csv_options` go to
    `pandas.read_csv` (``dtype=``, ``keep_default_na=``, ``skiprows=``).

    Args:
        missing: the message when the file does not exist (a hint where it comes from); default
            ``cannot read <what>: file not found``.
        columns: columns the table must have.
        allow_empty: a CSV with no columns at all (what `write_table` writes for an empty table) is an empty
            DataFrame rather than an error.

    Raises:
        `error` (SchemaError by default), one line naming the file, ``cannot read <what>: <why>``: the
        file is not there (``file not found``, or `missing`), is a folder, or the reader's first line;
        ``missing column(s): a, b`` when it lacks some of `columns`.
    """
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise error(missing or f"cannot read {what}: file not found", path)
    if not path.is_file():
        raise error(f"cannot read {what}: a folder, not a file", path)
    try:
        if path.suffix in PARQUET_SUFFIXES:
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, **({"sep": "\t"} if path.suffix == ".tsv" else {}), **csv_options)
    except pd.errors.EmptyDataError:
        if not allow_empty:
            raise error(f"cannot read {what}: the file holds no table", path) from None
        df = pd.DataFrame()
    except Exception as exc:  # pandas' and pyarrow's errors for a damaged or foreign file
        text = str(exc).strip()
        raise error(f"cannot read {what}: {text.splitlines()[0] if text else type(exc).__name__}", path) from None
    absent = [c for c in columns if c not in df.columns]
    if absent:
        raise error(f"missing column(s): {', '.join(absent)}", path)
    return df


def to_jsonable(obj: Any) -> Any:
    """Convert dataclasses, numpy arrays/scalars, paths and tuples into plain JSON types."""
    import numpy as np

    if is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and (obj != obj or obj in (float("inf"), float("-inf"))):
        return None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    return obj


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file, or of every file below a directory (sorted by relative path)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    if path.is_dir() and (path / "text_data").is_dir() and (path / "stats").is_dir():
        # a HARMONIC run folder: what sa reads of it (its videos would take minutes to hash)
        files = [p for p in files if p.relative_to(path).parts[0] in ("text_data", "stats")]
    for file in files:
        if path.is_dir():
            digest.update(str(file.relative_to(path)).encode())
        with open(file, "rb") as fh:
            while block := fh.read(chunk):
                digest.update(block)
    return digest.hexdigest()


def _versions() -> dict[str, str]:
    from importlib import metadata

    names = ["numpy", "scipy", "pandas", "pyarrow", "statsmodels", "matplotlib", "mcap", "rosbags", "pybullet"]
    out = {"sa": __version__, "python": platform.python_version()}
    for name in names:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def build_manifest(
    inputs: Sequence[str | Path],
    config: Any,
    seed: int | None = None,
    extra: Mapping[str, Any] | None = None,
    hashes: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The run manifest of DESIGN §8: inputs with SHA-256, effective config, versions, seed, command line.

    `hashes`: SHA-256 of inputs already hashed in this run (by ``str(path)``), so they are not read again.
    """
    known = hashes or {}
    return {
        "command": sys.argv[:],
        "inputs": [{"path": str(p), "sha256": known.get(str(p)) or sha256_file(p)} for p in inputs],
        "config": to_jsonable(config),
        "seed": seed,
        "versions": _versions(),
        **(dict(extra) if extra else {}),
    }


def write_manifest(
    run_dir: str | Path,
    inputs: Sequence[str | Path],
    config: Any,
    seed: int | None = None,
    extra: Mapping[str, Any] | None = None,
    hashes: Mapping[str, str] | None = None,
) -> Path:
    """Write `run_dir/manifest.json` (always replaced: it describes the run that wrote the directory);
    `hashes` as for `build_manifest`."""
    manifest = build_manifest(inputs, config, seed, extra, hashes)
    return write_json(Path(run_dir) / "manifest.json", manifest, force=True)


# ---------------------------------------------------------------------------------------- run directories

PARTIAL_SUFFIX = ".partial"  # hidden siblings `.NAME.XXXX.partial` hold a run directory being built


def stale_partials(out: str | Path) -> list[Path]:
    """Hidden temporary siblings a run into `out` left behind (an interrupted or crashed run)."""
    out = Path(out)
    if not out.parent.is_dir():
        return []
    return sorted(
        p for p in out.parent.iterdir()
        if p.name.startswith(f".{out.name}.") and (p.name.endswith(PARTIAL_SUFFIX) or p.name.endswith(".old"))
    )


def _replaceable(out: Path) -> bool:
    """An existing `out` that --force may replace: a file, an empty folder, or a run (has manifest.json)."""
    if not out.is_dir():
        return True
    entries = [p for p in out.iterdir() if not p.name.startswith(".")]
    return not entries or (out / "manifest.json").is_file()


@contextlib.contextmanager
def run_directory(out: str | Path, force: bool = False) -> Iterator[Path]:
    """Build a run directory in a hidden temporary sibling; rename it onto `out` when the block succeeds.

    Two runs on one `out` cannot mix their files: each builds its own sibling, and the second to finish
    is refused (`OutputExistsError`) unless `force`. An interrupted run leaves no `out` (its sibling is
    removed; one killed outright leaves a hidden ``.NAME.*.partial`` that `--force` removes). With
    `force`, an existing run (a folder with ``manifest.json``), an empty folder or a file is replaced
    whole; a non-empty folder without a manifest is refused (it is not ours to delete).

    Yields:
        The temporary folder to write into (write ``manifest.json`` last).

    Raises:
        OutputExistsError: `out` exists (without `force`), appeared while the run was built, or is a
            non-empty folder that is not a run directory.
    """
    out = Path(os.path.abspath(out))  # "." and "run/" get a name and a parent
    if force:
        for stale in stale_partials(out):
            shutil.rmtree(stale, ignore_errors=True) if stale.is_dir() else stale.unlink(missing_ok=True)
    check_writable(out, force)
    if out.exists() and not _replaceable(out):
        raise OutputExistsError("exists and is not a run directory (no manifest.json); not replaced", out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=PARTIAL_SUFFIX, dir=out.parent))
    try:
        yield tmp
        _publish(tmp, out, force)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _publish(tmp: Path, out: Path, force: bool) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; give the run the mode a plain mkdir would
    old: Path | None = None
    if out.exists() or out.is_symlink():
        if not force:
            raise OutputExistsError("appeared while this run was being written (another run?); not replaced", out)
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
        os.rmdir(old)
        os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError as exc:
        if old is not None:
            os.rename(old, out)
        raise OutputExistsError(f"cannot move the finished run into place ({exc.strerror})", out) from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)


def require_complete(run: str | Path, what: str = "run directory") -> Path:
    """Refuse a run directory without ``manifest.json`` (an interrupted or still running run).

    Raises:
        SchemaError: `run` is not a folder. IncompleteRunError: it has no manifest.json.
    """
    run = Path(run)
    if not run.is_dir():
        raise SchemaError(f"not a {what} (no such folder)", run)
    if not (run / "manifest.json").is_file():
        raise IncompleteRunError(
            f"incomplete {what}: no manifest.json (interrupted or still being written); rerun the command that "
            "writes it",
            run,
        )
    return run


def incomplete_studies(paths: Sequence[str | Path]) -> list[Path]:
    """Study folders among (or above) `paths` that have ``logs/`` but no ``manifest.json``.

    A study written by `sa simulate study` gets its manifest last; a folder whose ``logs/`` sits beside
    nothing but the study's own files (study.toml, subjects.csv, likert.csv) and no manifest was
    interrupted (by an older `sa`, or killed outright) and may hold only part of the study.
    """
    own = {"logs", "study.toml", "subjects.csv", "likert.csv"}
    found: list[Path] = []
    for p in map(Path, paths):
        for folder in ([p, p.parent] if p.is_dir() else [p.parent, p.parent.parent]):
            logs = folder / "logs"
            if not logs.is_dir() or (folder / "manifest.json").exists() or folder in found:
                continue
            if p.resolve() != folder.resolve() and logs.resolve() not in [p.resolve(), *p.resolve().parents]:
                continue
            names = {q.name for q in folder.iterdir() if not q.name.startswith(".")}
            if names <= own:
                found.append(folder)
    return found
