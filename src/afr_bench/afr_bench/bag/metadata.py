"""rosbag2 ``metadata.yaml`` (bag format version 9, ROS 2 Jazzy) for MCAP bags.

Layout as written by rosbag2 Jazzy's ``ros2 bag record -s mcap`` (and read by ``ros2 bag play``/``info``):
``rosbag2_bagfile_information`` with version, storage_identifier ``mcap``, relative_file_paths, duration,
starting_time, message_count, topics_with_message_count (name, type, serialization_format ``cdr``,
offered_qos_profiles as a list of QoS mappings, type_description_hash), compression_format/mode (empty: MCAP
compresses chunks inside the file, which rosbag2 treats as storage-level, not bag-level compression), files,
custom_data, ros_distro.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

BAG_VERSION = 9
ROS_DISTRO = "jazzy"
# RMW_DURATION_INFINITE as rosbag2 writes it into metadata.yaml.
_INF = {"sec": 9223372036, "nsec": 854775807}


def qos_profile(transient_local: bool = False, depth: int = 100, reliable: bool = True) -> dict:
    """One offered QoS profile in rosbag2 v9 form (bench contract: reliable, keep-last 100)."""
    return {
        "history": "keep_last",
        "depth": int(depth),
        "reliability": "reliable" if reliable else "best_effort",
        "durability": "transient_local" if transient_local else "volatile",
        "deadline": dict(_INF),
        "lifespan": dict(_INF),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INF),
        "avoid_ros_namespace_conventions": False,
    }


def qos_yaml(profiles: list[dict]) -> str:
    """QoS list as the YAML string rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False)


@dataclass
class TopicInfo:
    name: str
    type: str
    type_hash: str
    qos: list[dict] = field(default_factory=lambda: [qos_profile()])
    count: int = 0


@dataclass
class FileInfo:
    path: str           # relative to the bag directory
    start_ns: int = 0
    end_ns: int = 0
    count: int = 0


def build(topics: list[TopicInfo], files: list[FileInfo], custom_data: dict[str, str] | None = None) -> dict:
    """The metadata document (a dict ready for YAML)."""
    used = [f for f in files if f.count > 0]
    start = min((f.start_ns for f in used), default=0)
    end = max((f.end_ns for f in used), default=0)
    return {
        "rosbag2_bagfile_information": {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [f.path for f in files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f.count for f in files),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": t.qos,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                    "duration": {"nanoseconds": max(0, f.end_ns - f.start_ns)},
                    "message_count": f.count,
                }
                for f in files
            ],
            "custom_data": dict(custom_data) if custom_data else None,
            "ros_distro": ROS_DISTRO,
        }
    }


def dump(doc: dict) -> str:
    return yaml.safe_dump(doc, default_flow_style=False, sort_keys=False)


def write(bag_dir: Path, doc: dict) -> Path:
    """Write ``metadata.yaml`` atomically (tmp + rename) so a crash never leaves half a file."""
    path = Path(bag_dir) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(dump(doc), encoding="utf-8")
    os.replace(tmp, path)
    return path


def read(bag_dir: Path) -> dict | None:
    path = Path(bag_dir) / "metadata.yaml"
    if not path.is_file():
        return None
    return yaml.safe_load(path.read_text(encoding="utf-8"))
