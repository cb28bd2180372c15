"""The canonical `Trial`: one trial's metadata and arrays on one clock at the analysis rate (DESIGN §2).

The definitions (and the array conventions: shapes, units, quaternion order) live in the leaf module
`sa_cli.data`, which imports no reader/writer stack; this module re-exports them.
"""

from sa_cli.data import (
    GROUPS,
    INTERFACES,
    SCHEMA_VERSION,
    STAGES,
    GoalChange,
    HumanPrediction,
    Trial,
    TrialEvent,
    TrialInfo,
)

__all__ = [
    "GROUPS",
    "INTERFACES",
    "SCHEMA_VERSION",
    "STAGES",
    "GoalChange",
    "HumanPrediction",
    "Trial",
    "TrialEvent",
    "TrialInfo",
]
