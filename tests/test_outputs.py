"""sa_cli.outputs: no overwrite without force, atomic writes, file modes, manifests."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest

from sa_cli.errors import OutputExistsError
from sa_cli.outputs import atomic_path, sha256_file, write_json, write_manifest, write_table, write_text


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    target = write_text(tmp_path / "a.txt", "one")
    with pytest.raises(OutputExistsError):
        write_text(target, "two")
    assert target.read_text() == "one"
    write_text(target, "two", force=True)
    assert target.read_text() == "two"


def test_failed_write_leaves_nothing_behind(tmp_path: Path) -> None:
    target = tmp_path / "b.csv"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_a_file_that_appears_while_writing_is_not_replaced(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    with pytest.raises(OutputExistsError, match="appeared while"):
        with atomic_path(target) as tmp:
            tmp.write_text("ours")
            target.write_text("another run's")  # another run finished first
    assert target.read_text() == "another run's"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temporary file left
    with atomic_path(target, force=True) as tmp:  # --force replaces it
        tmp.write_text("ours")
    assert target.read_text() == "ours"


def test_outputs_get_the_umask_mode_not_0600(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    try:
        path = write_table(pd.DataFrame({"a": [1]}), tmp_path / "t.parquet")
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644


def test_manifest_records_inputs_and_config(tmp_path: Path) -> None:
    data = write_text(tmp_path / "in.txt", "abc")
    write_manifest(tmp_path / "run", [data], {"x": 1}, seed=5)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    # sha256("abc"), worked out independently
    assert manifest["inputs"][0]["sha256"] == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert sha256_file(data) == manifest["inputs"][0]["sha256"]
    assert manifest["config"] == {"x": 1} and manifest["seed"] == 5 and "numpy" in manifest["versions"]
    write_json(tmp_path / "n.json", {"nan": float("nan")})
    assert json.loads((tmp_path / "n.json").read_text()) == {"nan": None}
