"""Lockstep protocol and QoS constants shared by every node (docs/ARCHITECTURE.md, "QoS and the lockstep").

Pure numbers: the rclpy profiles built from them are in :mod:`afr_hil_common.ros_qos`.
"""
from __future__ import annotations

CONTROL_RATE_HZ = 100.0          # the bench's control / publish rate [Hz]
CONTROL_DT_S = 1.0 / CONTROL_RATE_HZ

# Reader and writer history depths [samples].
LOCKSTEP_DEPTH = 100             # readers that gate the lockstep (plant <-> input node, controllers)
WRITER_DEPTH = 2000              # writers of per-step topics: 20 s at 100 Hz, so a lagging reader loses nothing
MONITOR_READER_DEPTH = 10000     # readers that do not gate the lockstep (recorder, catalyst)
STATUS_DEPTH = 1                 # /controller/status (transient local: the newest state per controller)

# Latched topics: their readers want the writers' newest samples on joining (status, grant, event logs). The
# per-step writers are transient-local too, but only for a recorder that joins late (its history fills the gap);
# a viewer or a controller joining late reads them volatile (live samples only).
LATCHED_TOPICS = frozenset({"/controller/status", "/plant/injector_grant", "/plant/fault_events",
                            "/controller/diagnosis"})

# Lockstep timing (wall clock) [s].
FIRST_ANSWER_TIMEOUT_S = 10.0    # wait for a controller's very first injector command
INJECTOR_TIMEOUT_S = 0.25        # default wait for the injector command of a step before holding the last one
REPUBLISH_S = 2.0                # a step still unanswered after this is published again (a lost sample)
PEER_DEAD_AFTER_S = 2.5          # a controller peer silent and absent from the graph this long counts as dead


def fallback_fuel_kg_s(maf_kg_s: float, afr_stoich: float) -> float:
    """The plant watchdog's fuel for a step without a command [kg/s]: open-loop stoichiometric fuel from the air
    flow through the throttle (the plant applies it; a controller taking the injector over tracks it)."""
    return max(maf_kg_s, 0.0) / afr_stoich
