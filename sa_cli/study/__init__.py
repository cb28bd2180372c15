"""Real studies (docs/studies.md): a study description (`study.toml`) says which recordings are which
subject × condition × block, how a session splits into trials, which metrics each trial has and which
design the tests use.

* :mod:`sa_cli.study.spec` — the description, validated once into frozen dataclasses;
* :mod:`sa_cli.study.segment` — trial windows from marker messages, one trial per recording, or a table;
* :mod:`sa_cli.study.metrics` — the composable metric kinds, evaluated on decoded topics;
* :mod:`sa_cli.study.analysis` — trial table → subject × cell aggregates → tests (one path for every study).

Reading recordings and writing run directories live in :mod:`sa_cli.pipelines.study`.
"""

from sa_cli.study.spec import Study, load_study

__all__ = ["Study", "load_study"]
