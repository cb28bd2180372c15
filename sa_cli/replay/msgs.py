"""Message types of the study log (schema v1): the `sa_msgs` definitions and the typestores that know them.

The `.msg` files live in `data/schemas/sa_msgs/msg/`. `typestore(ros_version)` returns a rosbags typestore
(ROS 2 Humble or ROS 1 Noetic) with every `sa_msgs` type registered; `msgdef(name, ros_version)` gives the
full self-describing definition text embedded in recordings (MCAP `ros2msg` schema, ROS1 `message_definition`).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, cast

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sa_cli.resources import schema_dir

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Constdefs, Fielddefs, FieldDesc
    from rosbags.typesys.store import Msg, Msgarg, Typestore

SA_PACKAGE = "sa_msgs"

#: The schema-v1 topic table (DESIGN §2): topic -> message type.
SA_TOPICS: dict[str, str] = {
    "/sa/trial": "sa_msgs/msg/TrialInfo",
    "/sa/goals": "sa_msgs/msg/GoalSet",
    "/sa/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/sa/joint_states": "sensor_msgs/msg/JointState",
    "/sa/interface/raw": "sensor_msgs/msg/Joy",
    "/sa/mode": "sa_msgs/msg/ControlMode",
    "/sa/cmd/user": "geometry_msgs/msg/TwistStamped",
    "/sa/cmd/gripper": "sa_msgs/msg/GripperCommand",
    "/sa/cmd/autonomy": "geometry_msgs/msg/TwistStamped",
    "/sa/cmd/robot": "geometry_msgs/msg/TwistStamped",
    "/sa/assistance": "sa_msgs/msg/Assistance",
    "/sa/goal_change": "sa_msgs/msg/GoalChange",
    "/sa/event": "sa_msgs/msg/TaskEvent",
    "/sa/human_prediction": "sa_msgs/msg/HumanPrediction",
    "/sa/bmi/body": "sa_msgs/msg/BodySignals",
    "/sa/cloud": "sensor_msgs/msg/PointCloud2",
}


@functools.cache
def sa_msg_texts() -> dict[str, str]:
    """The `sa_msgs` definitions: full type name (``sa_msgs/msg/X``) -> `.msg` text."""
    folder = schema_dir() / SA_PACKAGE / "msg"
    return {f"{SA_PACKAGE}/msg/{p.stem}": p.read_text() for p in sorted(folder.glob("*.msg"))}


def normalize_type(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (ROS1 names and rosbag2 names without ``/msg/``)."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


@functools.cache
def typestore(ros_version: int = 2) -> Typestore:
    """A rosbags typestore (ROS 2 Humble or ROS 1 Noetic) with the `sa_msgs` types registered.

    Args:
        ros_version: 1 or 2.

    Returns:
        The typestore (cached; register foreign types into a copy via `fresh_typestore`).
    """
    return fresh_typestore(ros_version)


def fresh_typestore(ros_version: int = 2) -> Typestore:
    """A new typestore with `sa_msgs` registered (for registering types embedded in one file)."""
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    store.register(dict(_sa_types()))
    return store


@functools.cache
def _sa_types() -> tuple[tuple[str, tuple[Constdefs, Fielddefs]], ...]:
    """The parsed `sa_msgs` definitions (parsed once per process; a fresh store registers them in ~1 ms)."""
    types: dict[str, tuple[Constdefs, Fielddefs]] = {}
    for name, text in sa_msg_texts().items():
        types.update(get_types_from_msg(text, name))
    return tuple(types.items())


@functools.lru_cache(maxsize=256)
def _parse_definition(name: str, text: str, fmt: str) -> tuple[tuple[str, tuple[Constdefs, Fielddefs]], ...]:
    """The types a definition text declares (cached: recordings of a study embed the same texts)."""
    from rosbags.typesys import get_types_from_idl

    types = get_types_from_idl(text) if fmt == "idl" else get_types_from_msg(text, name)
    return tuple(types.items())


@functools.cache
def msgdef(name: str, ros_version: int = 2) -> str:
    """The full definition text of a type with its dependencies (``MSG:`` sections), as embedded in files.

    Args:
        name: ``pkg/msg/Type``.
        ros_version: 1 (ROS1 `message_definition`) or 2 (`ros2msg` schema text).
    """
    return typestore(ros_version).generate_msgdef(name, ros_version=ros_version)[0]


@functools.cache
def md5sum(name: str) -> str:
    """The ROS1 md5sum of a type."""
    return typestore(1).generate_msgdef(name, ros_version=1)[1]


def register_embedded(store: Typestore, name: str, text: str, fmt: str = "msg") -> None:
    """Register a type (and the ``MSG:`` sections it embeds) from a definition text found in a file.

    Types already known to the store are kept (the embedded definition must agree for decoding to work).

    Args:
        store: the typestore to extend.
        name: full type name of the top-level type.
        text: the definition text.
        fmt: ``msg`` (ROS .msg format, ROS1 or ros2msg) or ``idl`` (ros2idl).
    """
    name = normalize_type(name)
    if name in store.fielddefs:
        return
    types = _parse_definition(name, text, fmt)
    store.register({k: v for k, v in types if k not in store.fielddefs})


def convert_obj(obj: object, store: Typestore, mt: str) -> Msg:
    """Rebuild a message object with the classes of `store` (ROS1 <-> ROS2: `Header.seq` added or dropped).

    Fields the target type lacks are dropped; fields the source lacks get zero / empty defaults.
    """
    cls = store.types[mt]
    _, fields_ = store.fielddefs[mt]
    kw: dict[str, Msgarg] = {}
    for name, desc in fields_:
        kw[name] = _convert_value(getattr(obj, name, None), store, desc)
    return cls(**kw)


def _convert_value(value: Msgarg | None, store: Typestore, desc: FieldDesc) -> Msgarg:
    if desc[0] == Nodetype.NAME:
        if value is None:
            return _default_obj(store, desc[1])
        return convert_obj(value, store, desc[1])
    if desc[0] == Nodetype.BASE:
        if value is not None:
            return value
        return "" if desc[1][0] in ("string", "wstring") else (False if desc[1][0] == "bool" else 0)
    sub = desc[1][0]
    if sub[0] == Nodetype.NAME:
        # rosbags holds an array or sequence of messages as a list of message objects
        return [convert_obj(v, store, sub[1]) for v in cast("list[Msg]", value or [])]
    if value is None:
        return [] if sub[1][0] in ("string", "wstring") else np.zeros(desc[1][1] if desc[0] == Nodetype.ARRAY else 0)
    return value


def _default_obj(store: Typestore, mt: str) -> Msg:
    _, fields_ = store.fielddefs[mt]
    return store.types[mt](**{name: _convert_value(None, store, desc) for name, desc in fields_})
