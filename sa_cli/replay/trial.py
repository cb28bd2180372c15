"""The canonical `Trial`: one trial's metadata and arrays on one clock at the analysis rate (DESIGN §2).

Every later stage (inference, statistics, simulation, robot replay) takes `Trial` objects and never
looks at a recording again. Arrays are numpy; times are seconds from the trial start (``t[0] == 0``);
the absolute start is kept in integer nanoseconds (`start_ns`).

Conventions:
    x        (N, 3)  end-effector position in the base frame, metres.
    q        (N, 4)  end-effector orientation, quaternion **(x, y, z, w)**.
    u_h      (N, 6)  user command in the task frame: (vx, vy, vz, wx, wy, wz), m/s and rad/s,
                     zero outside the DoFs of the active mode.
    gripper  (N,)    user gripper velocity command.
    mode     (N,)    active control-mode index (int); each change is one mode switch.
    goals    (G, 7)  candidate goal poses: position (3) + quaternion (x, y, z, w).
    true_goal (N,)   index into `goals` of the intended goal at each step (-1 when unknown);
                     piecewise when the participant pressed the goal-change button.

The definitions live in the leaf module `sa_cli.data` (no reader/writer stack); this module re-exports them.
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
