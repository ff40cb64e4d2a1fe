"""Message types of the bench for bags: rosbags typestore, ros2msg definitions, RIHS01 type hashes, topics.

Types come from the .msg files (the message contract): the installed interface package
(``<prefix>/share/afr_hil_msgs/msg``, found via the ament index) or, in a source checkout, ``msgs/afr_hil_msgs/msg``;
``AFR_HIL_MSGS_DIR`` overrides both. std_msgs/builtin_interfaces/rosgraph_msgs come from rosbags' Jazzy store.

Type description hashes (RIHS01, REP 2011) are what rosbag2 Jazzy stores in metadata.yaml
(``type_description_hash``) and in the MCAP channel metadata (``topic_type_hash``). rosidl writes them into
``share/<pkg>/msg/<Type>.json``; when that file exists its hash is used, otherwise rosbags computes the same hash
(test/bag checks they agree).
"""
from __future__ import annotations

import functools
import json
import os
import struct
import sys
from pathlib import Path

from afr_hil_common.lockstep import LATCHED_TOPICS
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MSG_PKG = "afr_hil_msgs"

# topic -> type (docs/ARCHITECTURE.md "Topics"). The recorder records these by default.
BENCH_TOPICS: dict[str, str] = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/engine/state": "afr_hil_msgs/msg/EngineState",
    "/engine/sensors": "afr_hil_msgs/msg/EcuSensors",
    "/engine/lambda": "afr_hil_msgs/msg/LambdaSensor",
    "/plant/diagnostics": "afr_hil_msgs/msg/PlantDiagnostics",
    "/plant/throttle_cmd": "afr_hil_msgs/msg/ThrottleCommand",
    "/plant/load_cmd": "afr_hil_msgs/msg/LoadCommand",
    "/plant/injector_cmd": "afr_hil_msgs/msg/InjectorCommand",
    "/vehicle/state": "afr_hil_msgs/msg/VehicleState",
    "/catalyst/state": "afr_hil_msgs/msg/CatalystState",
    "/controller/status": "afr_hil_msgs/msg/ControllerStatus",
    "/plant/injector_grant": "afr_hil_msgs/msg/InjectorGrant",
    "/plant/fault_events": "afr_hil_msgs/msg/FaultEvent",
    "/controller/diagnosis": "afr_hil_msgs/msg/DiagnosisStatus",
}
# Topics with a latched (transient-local) publisher in the contract, read transient-local by every reader.
TRANSIENT_LOCAL_TOPICS = LATCHED_TOPICS
# Every bench topic is written transient-local (afr_hil_common.ros_qos.WRITER_QOS, /clock included); the per-step
# topics' 20 s of history is what the recorder reads when a publisher is new to it (bag/catch_up.py). /clock is
# read best effort (a replay's /clock publisher may be best effort), so without history.
HISTORY_TOPICS = frozenset(BENCH_TOPICS) - {"/clock"} - TRANSIENT_LOCAL_TOPICS
# Event topics: their ``step`` says when something happened, not "one message per step" (no loss detection)
EVENT_TOPICS = frozenset({"/plant/fault_events", "/controller/diagnosis"})
LOCKSTEP_INPUT_TOPICS = ("/plant/throttle_cmd", "/plant/load_cmd")


def _share_dirs(pkg: str) -> list[Path]:
    """``<prefix>/share/<pkg>`` for every prefix of AMENT_PREFIX_PATH and the interpreter prefix (the venv
    is an ament prefix when the ROS wheels are installed, even without AMENT_PREFIX_PATH set)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    return [Path(p) / "share" / pkg for p in prefixes if (Path(p) / "share" / pkg).is_dir()]


def _candidate_msg_dirs() -> list[Path]:
    out: list[Path] = []
    env = os.environ.get("AFR_HIL_MSGS_DIR")
    if env:
        out.append(Path(env))
    out += [d / "msg" for d in _share_dirs(MSG_PKG)]
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "msgs" / MSG_PKG / "msg"
        if cand.is_dir():
            out.append(cand)
            break
    return out


def msg_dir() -> Path:
    """Directory holding afr_hil_msgs/msg/*.msg (ValueError if none is found)."""
    for d in _candidate_msg_dirs():
        if d.is_dir() and any(d.glob("*.msg")):
            return d
    raise ValueError("afr_hil_msgs .msg files not found: set AFR_HIL_MSGS_DIR or install afr_hil_msgs")


@functools.lru_cache(maxsize=1)
def bench_typestore():
    """rosbags typestore: ROS 2 Jazzy + afr_hil_msgs (from the .msg files)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    add = {}
    for p in sorted(msg_dir().glob("*.msg")):
        add.update(get_types_from_msg(p.read_text(encoding="utf-8"), f"{MSG_PKG}/msg/{p.stem}"))
    ts.register(add)
    return ts


def _json_hash(typename: str) -> str | None:
    pkg, _, name = typename.split("/")
    for d in (s / "msg" for s in _share_dirs(pkg)):
        f = d / f"{name}.json"
        if f.is_file():
            try:
                doc = json.loads(f.read_text(encoding="utf-8"))
                for h in doc.get("type_hashes", []):
                    if h.get("type_name") == typename:
                        return h["hash_string"]
            except (OSError, ValueError, KeyError):
                return None
    return None


@functools.lru_cache(maxsize=None)
def type_hash(typename: str) -> str:
    """RIHS01 type description hash of ``typename`` (``pkg/msg/Name``)."""
    return _json_hash(typename) or bench_typestore().hash_rihs01(typename)


@functools.lru_cache(maxsize=None)
def msg_definition(typename: str) -> str:
    """ros2msg schema text (main definition + ``MSG:`` sections of its dependencies), as rosbag2 embeds."""
    text, _ = bench_typestore().generate_msgdef(typename, ros_version=2)
    return text


def known_type(typename: str) -> bool:
    return typename in bench_typestore().fielddefs


# --------------------------------------------------------------------------------------- step counter access
@functools.lru_cache(maxsize=None)
def step_field(typename: str) -> str | None:
    """Name of the step counter field ("step" or "last_step") or None if the type has none."""
    if not known_type(typename):
        return None
    fields = bench_typestore().fielddefs[typename][1]
    names = {f[0]: f[1] for f in fields}
    for cand in ("step",):
        if cand in names and names[cand][1] == ("uint64", 0):
            return cand
    return None


@functools.lru_cache(maxsize=None)
def _fast_step(typename: str) -> bool:
    fields = bench_typestore().fielddefs[typename][1]
    return (len(fields) >= 2 and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header"
            and fields[1][0] == "step" and fields[1][1][1] == ("uint64", 0))


def step_of(typename: str, cdr: bytes) -> int | None:
    """Step counter of a serialized (CDR) message, None if the type has no ``step``.

    Fast path for the bench layout [Header, uint64 step, ...]: CDR = 4-byte encapsulation header, then
    stamp (int32 sec, uint32 nanosec), frame_id (uint32 length incl. NUL + bytes), padding to 8 (relative to
    the end of the encapsulation header), uint64 step. Little/big endian from the encapsulation id.
    """
    if step_field(typename) is None:
        return None
    if _fast_step(typename) and len(cdr) >= 16:
        little = cdr[1] & 1 == 1
        e = "<" if little else ">"
        (slen,) = struct.unpack_from(e + "I", cdr, 12)
        off = 16 + slen
        off += (-(off - 4)) % 8
        if off + 8 <= len(cdr):
            return struct.unpack_from(e + "Q", cdr, off)[0]
    msg = bench_typestore().deserialize_cdr(bytes(cdr), typename)
    return int(getattr(msg, "step"))


def decode(typename: str, cdr: bytes):
    """Deserialize CDR bytes into a rosbags message dataclass."""
    return bench_typestore().deserialize_cdr(bytes(cdr), typename)


def encode(typename: str, msg) -> bytes:
    """Serialize a rosbags message dataclass to CDR bytes (what rclpy publishes raw)."""
    return bytes(bench_typestore().serialize_cdr(msg, typename))


def with_step(typename: str, cdr: bytes, step: int) -> bytes:
    """Copy of a serialized message with its ``step`` replaced (used when a player holds the last command)."""
    msg = decode(typename, cdr)
    msg.step = int(step)
    return encode(typename, msg)


def rclpy_class(typename: str):
    """The rclpy message class for ``pkg/msg/Name`` (imports the generated Python package)."""
    import importlib

    pkg, _, name = typename.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)

