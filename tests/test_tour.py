"""The README's tour and every command's `--help` example, run as written.

The tour's lines are read from README.md (the first ```sh block under "A short tour") and run one after
the other in an empty folder, as a new user would paste them; each line finds what the earlier lines
wrote (β tables through the replay manifest, likert.csv beside the recordings, observers' predictions in
the recordings), so `sa report` draws every figure without extra flags. The help examples then run in the
same folder (an example that is a tour line has run already); one that cannot run there is listed in
`SKIP` with the reason.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest
import typer
from conftest import external_root

from sa_cli.cli import app, main

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def _in(directory: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(directory)
    try:
        yield
    finally:
        os.chdir(old)


def readme_tour() -> list[list[str]]:
    """The tour's command lines (words, as the shell splits them; continuation lines joined, comments cut)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## A short tour", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    lines = [shlex.split(line, comments=True) for line in block.replace("\\\n", " ").splitlines()]
    return [words for words in lines if words]


def _commands(group: object, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], object, bool]]:
    """(path, command, is_group) for every group and command under `group`."""
    for name, command in sorted(group.commands.items()):  # type: ignore[attr-defined]
        is_group = hasattr(command, "commands")
        yield (*prefix, name), command, is_group
        if is_group:
            yield from _commands(command, (*prefix, name))


def _examples(help_text: str) -> list[list[str]]:
    out = []
    for line in help_text.splitlines():
        if "Example:" in line:
            text = line.split("Example:", 1)[1].strip().split("   ", 1)[0]  # a trailing "   (note)" is prose
            out.append(shlex.split(text))
    return out


def help_examples(groups: bool = False) -> list[tuple[str, list[str]]]:
    """("sa log info", words) for every "Example:" line of every command's help (or of every group's)."""
    root = typer.main.get_command(app)
    if groups:
        found = [("sa", words) for words in _examples(root.help or "")]
    else:
        found = []
    for path, command, is_group in _commands(root):
        if is_group == groups:
            found.extend((" ".join(("sa", *path)), words) for words in _examples(command.help or ""))  # type: ignore[attr-defined]
    return found


def run_sa(words: list[str]) -> None:
    """Run one `sa ...` line in this process, with the shell's glob expansion; it must exit 0."""
    assert words[0] == "sa", words
    args: list[str] = []
    for w in words[1:]:
        args.extend((sorted(glob.glob(w)) or [w]) if any(c in w for c in "*?") else [w])
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 0, " ".join(words)


@pytest.fixture(scope="module")
def tour(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An empty folder after every line of the README's tour."""
    folder = tmp_path_factory.mktemp("tour")
    with _in(folder):
        for words in readme_tour():
            run_sa(words)
    return folder


def test_the_tour_is_what_the_readme_says() -> None:
    lines = readme_tour()
    assert lines[0][:3] == ["sa", "simulate", "study"] and len(lines) >= 15
    assert all(words[0] == "sa" for words in lines)
    anova = next(w for w in lines if w[1:3] == ["stats", "anova"])  # the continuation line was joined
    assert anova[-2:] == ["--posthoc", "holm"]


@pytest.mark.slow
def test_readme_tour_runs_and_finds_every_input(tour: Path) -> None:
    run = tour / "run"
    assert (run / "metrics" / "human_inference.csv").is_file()  # observers recorded in the teleop trials
    assert (run / "metrics" / "likert_summary.csv").is_file()  # stats summarize found study/likert.csv itself
    assert (tour / "peers" / "manifest.json").is_file()
    figures = {p.stem for p in (run / "figures").glob("*.png")}
    for name in ("fig6_5_human_vs_autonomy", "fig6_6_correct_confident", "fig6_7_logloss_curve",
                 "fig6_8_logloss_bars", "fig6_9_beta_compare", "fig6_10_assistance", "fig6_11_likert"):
        assert name in figures, name
    assert (run / "report.html").stat().st_size > 10_000
    assert (tour / "trial.bag").read_bytes()[:13] == b"#ROSBAG V2.0\n"
    assert (tour / "robot_trial" / "summary.json").is_file()  # robot replay found the sa map by itself
    assert (tour / "bmi-analysis" / "summary.json").is_file()


# Examples that cannot run in the tour's folder, and why (each one runs elsewhere, named here).
SKIP: dict[str, str] = {
    "sa demo": "the whole pipeline on the full study (minutes): `make demo` and tests/test_demo.py run it",
    "sa simulate study": "the full 8-subject ch.-6 study (minutes); the tour runs it with --design small",
    "sa simulate bmi": "6 participants (about a minute); the tour runs 2",
    "sa perceive scenes": "renders 50 scenes (minutes); the tour renders 2",
    "sa perceive score-grasps": "renders and scores 100 scenes (minutes); tests/test_grasping.py scores a few",
    "sa infer compare": "needs recordings that logged the robot's own belief online (the `logged` method)",
    "sa study": "the repository's data/studies/*.toml over a real study's exported sessions (argallab's ciaa "
                "data, external); the tests of `sa study` run them",
    "sa robot grasp": "50 simulated grasp trials per grasp (minutes); tests/test_robot_grasp.py runs a few",
    "sa perceive docking trial.mcap": "a real robot's recording with a PointCloud2 topic and /tf "
                                      "(tests/test_perception_cloud.py writes one)",
    "sa perceive grasps trial.mcap#/camera/points@0": "a real robot's recording with a PointCloud2 topic and /tf",
}
# Examples that read real third-party recordings: the names they use, linked from the external data.
EXTERNAL: dict[str, dict[str, str]] = {
    "sa infer confusion": {"calib/S01.bag": "argallab/snp/andrewtest_p_phm_given_phi_2021-11-19-22-55-46.bag",
                           "calib/S02.bag": "argallab/snp/andrewtest_p_phm_given_phi_2021-11-19-22-55-46.bag"},
    "sa log tf": {"kd_data": "argallab/kd"},
    "sa perceive descriptors": {"bun0.pcd": "pcl/pcl_test_bun0.pcd"},
}
# The order the examples run in, so that each finds what an earlier one wrote (betas.csv, run/, ...).
ORDER = [
    "sa log info", "sa log convert", "sa log export", "sa log tf", "sa fit-beta", "sa infer replay",
    "sa infer evaluate", "sa infer compare", "sa infer confusion", "sa stats summarize", "sa stats anova",
    "sa report", "sa robot counterfactual", "sa robot replay", "sa perceive docking", "sa perceive score",
    "sa perceive segment", "sa perceive grasps", "sa perceive descriptors", "sa robot grasp",
    "sa simulate trial", "sa perceive score-trials", "sa bmi calibrate", "sa bmi analyze",
]


def _skip_reason(command: str, words: list[str]) -> str | None:
    """SKIP's reason for this example: by command and first argument, else by command, else by its group."""
    parts = command.split()
    first = words[len(parts)] if len(words) > len(parts) else ""
    keys = [f"{command} {first}"] + [" ".join(parts[:k]) for k in range(len(parts), 1, -1)]
    return next((SKIP[k] for k in keys if k in SKIP), None)


def test_every_help_example_is_run_or_explained() -> None:
    examples = help_examples()
    assert len(examples) >= 25
    for command, words in examples:
        assert " ".join(words[: len(command.split())]) == command, (command, words)
        assert command in ORDER or _skip_reason(command, words), f"{command}: add its example to ORDER or SKIP"


def test_group_examples_are_command_examples() -> None:
    """A group's help (sa log, sa infer, ...) shows one of its commands' examples (or its start), run below."""
    leaves = [words for _, words in help_examples()]
    for group, words in help_examples(groups=True):
        assert any(leaf[: len(words)] == words for leaf in leaves), f"{group} --help: {' '.join(words)} is no example"


def _same(a: list[str], b: list[str]) -> bool:
    return [w.rstrip("/") for w in a] == [w.rstrip("/") for w in b]


@pytest.mark.slow
def test_every_help_example_runs_as_written(tour: Path) -> None:
    """In the tour's folder, after the tour: an example that is a tour line has run there already."""
    lines = readme_tour()
    if not (tour / "gt").exists():
        (tour / "gt").symlink_to(tour / "scenes")  # `sa perceive scenes gt/ ...` (skipped) would have made it
    ran, by_tour, skipped = [], [], []
    examples = sorted(help_examples(), key=lambda e: ORDER.index(e[0]) if e[0] in ORDER else len(ORDER))
    with _in(tour):
        for command, words in examples:
            if any(_same(words, line) for line in lines):
                by_tour.append(command)
                continue
            reason = _skip_reason(command, words)
            if reason is None and command in EXTERNAL:
                if not external_root().is_dir():
                    reason = "external data absent"
                else:
                    for name, source in EXTERNAL[command].items():
                        Path(name).parent.mkdir(parents=True, exist_ok=True)
                        if not Path(name).exists():
                            Path(name).symlink_to(external_root() / source)
            if reason is not None:
                skipped.append((command, reason))
                continue
            run_sa(words)
            ran.append(command)
    assert {"sa fit-beta", "sa infer replay", "sa stats summarize", "sa report", "sa bmi analyze"} <= set(by_tour)
    assert len(ran) + len(by_tour) >= 20, (ran, by_tour, skipped)
