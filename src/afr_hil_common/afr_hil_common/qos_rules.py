"""Which QoS a reader asks of a topic's publishers (ROS-free rule; ``ros_qos.matching_reader_qos`` and the
recorder, afr_bench/bag/recorder.py, apply it).

As rosbag2's recorder (rosbag2_transport/src/rosbag2_transport/qos.cpp, ``adapt_request_to_offers``): reliable
only if every publisher offers reliable, transient-local only if every publisher offers transient-local, never
more than the topic's contract asks (reliable but /clock; transient-local for the latched topics; the per-step
topics' history is read by ``catch_up``'s readers). A request stronger than any one offer matches nothing from
that publisher, so the recorder steps down as soon as a publisher offers less; rosbag2 only warns there
(``warn_if_new_qos_for_subscribed_topic``) and loses that publisher's messages.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True)
class Request:
    """What a reader asks: reliable (else best effort) and transient-local (else volatile)."""

    reliable: bool
    transient_local: bool

    def describe(self) -> str:
        return (("reliable" if self.reliable else "best effort") + ", "
                + ("transient-local" if self.transient_local else "volatile"))


@dataclass(frozen=True)
class Offer:
    """What one publisher offers (from the graph: ``get_publishers_info_by_topic``)."""

    reliable: bool
    transient_local: bool


def adapt(contract: Request, offers: Iterable[Offer]) -> Request:
    """The request for a topic given the publishers now on it: the contract, weakened to what all of them offer
    (with none on the graph yet: the contract)."""
    offers = list(offers)
    return Request(reliable=contract.reliable and all(o.reliable for o in offers),
                   transient_local=contract.transient_local and all(o.transient_local for o in offers))


def step_down(current: Request, offers: Iterable[Offer]) -> Request | None:
    """The weaker request to switch to if some publisher cannot match ``current`` (it offers less), else None.
    Never steps up: a reader that asked less matches every publisher already."""
    offers = list(offers)
    if all((o.reliable or not current.reliable) and (o.transient_local or not current.transient_local)
           for o in offers):
        return None
    return adapt(current, offers)
