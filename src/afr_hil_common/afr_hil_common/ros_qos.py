"""rclpy QoS profiles built from :mod:`afr_hil_common.lockstep` (node layer only: imports rclpy)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .qos_rules import Offer, Request, adapt
from .lockstep import LATCHED_TOPICS, LOCKSTEP_DEPTH, MONITOR_READER_DEPTH, STATUS_DEPTH, WRITER_DEPTH


def _reliable(depth: int, durability=DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


LOCKSTEP_QOS = _reliable(LOCKSTEP_DEPTH)          # readers that gate the lockstep
# Writers of per-step topics: 20 s of history, transient-local so that a recorder matching late (a restarted
# publisher or recorder, chaos runs) still gets the samples it missed; volatile readers are served live only.
WRITER_QOS = _reliable(WRITER_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)
MONITOR_QOS = _reliable(MONITOR_READER_DEPTH)     # readers that may lag (recorder, catalyst)
STATUS_QOS = _reliable(STATUS_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)
# latched histories: a late reader (recorder, `afr-bench fault --list`) gets every event, writer and reader alike
FAULT_EVENTS_QOS = _reliable(1000, DurabilityPolicy.TRANSIENT_LOCAL)   # /plant/fault_events
DIAGNOSIS_QOS = _reliable(100, DurabilityPolicy.TRANSIENT_LOCAL)       # /controller/diagnosis


def matching_reader_qos(node, topic: str, depth: int = 100, history: bool | None = None) -> QoSProfile:
    """A reader's QoS compatible with every publisher now on ``topic`` (as ``ros2 topic echo`` chooses it): reliable
    only if every publisher offers it; at least one sample per publisher (a latched topic's last message of each,
    e.g. several controllers' status). Transient-local (the writers' history on joining) only if every publisher
    offers it and ``history`` asks for it; by default (None) for the latched topics, not for the per-step ones,
    whose 20 s history is there for a late recorder, not for a viewer that wants the present."""
    pubs = node.get_publishers_info_by_topic(topic)
    want_history = topic in LATCHED_TOPICS if history is None else bool(history)
    # no publisher yet: best effort, volatile (matches whatever comes)
    req = adapt(Request(reliable=bool(pubs), transient_local=bool(pubs) and want_history), map(offer_of, pubs))
    return reader_qos(req, max(int(depth), len(pubs)))


def offer_of(info) -> Offer:
    """What one publisher (a ``get_publishers_info_by_topic`` entry) offers."""
    return Offer(reliable=info.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                 transient_local=info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)


def reader_qos(req: Request, depth: int) -> QoSProfile:
    """The keep-last reader profile of ``req``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE if req.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if req.transient_local else DurabilityPolicy.VOLATILE)
