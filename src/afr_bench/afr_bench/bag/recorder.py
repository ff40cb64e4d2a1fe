"""``afr-bench record``: rclpy recorder writing the bench topics to a rosbag2 MCAP bag under ``bags/<name>/``.

Subscriptions are raw (``raw=True``): the serialized CDR bytes from the middleware are written unchanged, so a
replay publishes exactly what was recorded. Log time = receive time (system clock, like ``ros2 bag record``;
``--use-sim-time``: the /clock time), publish time = the publisher's source timestamp.

Loss check: every bench message carries its lockstep ``step``; at the end the recorder reports, per topic,
missing steps inside the range it saw, duplicates, and ranges shorter than the union over topics, and writes
the report into ``<bag>/recording.json``. Exit code 0 also when gaps are found (the report says so), 2 for
usage errors.

Offered QoS (as ``ros2 bag record``): at a topic's first message the QoS of every publisher then matched
(``get_publishers_info_by_topic``, as reported -- history/depth are not carried by discovery) becomes the topic's
record in every file's channel and in metadata.yaml; a publisher that appears later (a node started mid-run)
has its messages recorded but is not added to the list (as rosbag2_transport/src/rosbag2_transport/recorder.cpp).

Requested QoS (``afr_hil_common.qos_rules``): per topic the contract (reliable but /clock; transient-local for the latched
topics), weakened to what the publishers on the graph offer; checked every second, and a subscription a new
publisher cannot match is replaced by a weaker one (the old one is drained until the new one has matched). The
bench's per-step writers keep 20 s of transient-local history: when a publisher the recorder has not seen
appears (and when the recorder starts), a temporary transient-local reader on that topic gets the samples it
missed (``catch_up``). Samples received twice are written once (``seen.SeenSamples``; counted as
``duplicates_dropped`` in the report).

Crash safety: see writer.py (write-through records, chunk closed every ``--flush-interval-s``); after a
SIGKILL run ``afr-bench reindex <bag>``. ``--append`` then continues that (repaired) bag in a new split file (a
recorder restarted mid-run, bench/chaos.py); its ``recording.json`` covers the whole bag, so the steps lost
while no recorder ran show as gaps.
"""
from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from afr_hil_common.lockstep import WRITER_DEPTH
from afr_hil_common.qos_rules import Offer, Request, adapt, step_down
from afr_hil_spin.argv import split_command_line

from . import gaps
from . import metadata as md
from . import typestore as ts
from .catch_up import CatchUp
from .seen import SeenSamples
from .writer import COMPRESSIONS, BagWriter, WriterOptions


def default_bag_root() -> Path:
    """``<repo>/bags`` in a source checkout, else ``./bags``."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "bags").is_dir() and (parent / "msgs").is_dir():
            return parent / "bags"
    return Path.cwd() / "bags"


def parse_topics(selected: list[str] | None, exclude: list[str] | None) -> dict[str, str]:
    """Topic selection: names from BENCH_TOPICS, or ``name:pkg/msg/Type`` for anything else."""
    out: dict[str, str] = {}
    if not selected:
        out = dict(ts.BENCH_TOPICS)
    else:
        for item in selected:
            if ":" in item:
                name, typ = item.split(":", 1)
            elif item in ts.BENCH_TOPICS:
                name, typ = item, ts.BENCH_TOPICS[item]
            else:
                raise ValueError(f"--topics: {item!r} is not a bench topic; give it as NAME:pkg/msg/Type")
            if not ts.known_type(typ):
                raise ValueError(f"--topics: type {typ!r} of {name} is unknown to the bench typestore")
            out[name] = typ
    for name in exclude or []:
        out.pop(name, None)
    if not out:
        raise ValueError("--topics: nothing to record")
    return out


def _qos_dict_from_endpoint(info) -> dict:
    """A publisher's offered QoS as rosbag2 v9 records it (rmw policy names, durations as {sec, nsec})."""
    q = info.qos_profile
    return {
        "history": q.history.name.lower(),
        "depth": int(q.depth),
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": md.duration_dict(q.deadline.nanoseconds),
        "lifespan": md.duration_dict(q.lifespan.nanoseconds),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": md.duration_dict(q.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


@dataclass(eq=False)
class _Reader:
    """One subscription the recorder takes messages from (``req``: the QoS it asked for)."""
    sub: object
    topic: str
    typ: str
    req: Request


@dataclass(eq=False)
class _Retiring:
    """A subscription replaced by a weaker one: drained until the replacement matched the ``publishers`` the
    graph had when it was made (or 10 s passed)."""
    old: _Reader
    new: _Reader
    since_s: float
    publishers: int


def _take(sub):
    """The next (raw bytes, message info) a subscription holds, or None."""
    with sub.handle:
        return sub.handle.take_message(sub.msg_type, True)


class Recorder:
    """The rclpy node part. ``spin()`` until stopped; ``finish()`` closes the bag and returns the gap report."""

    def __init__(self, writer: BagWriter, topics: dict[str, str], use_sim_time: bool = False,
                 node_name: str = "afr_bench_recorder", queue_depth: int = 10000,
                 qos_check_s: float = 1.0) -> None:
        import rclpy
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.rclpy = rclpy
        self.writer = writer
        self.topics = topics
        self.tracker = gaps.StepTracker()
        self.seen = SeenSamples()
        self.node = Node(node_name, parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        self.use_sim_time = use_sim_time
        self.queue_depth = int(queue_depth)
        self.qos_check_s = float(qos_check_s)
        self._next_qos_check = 0.0
        self._subs: list[_Reader] = []          # the ones taken from
        self._retiring: list[_Retiring] = []    # replaced ones, drained until their replacement matched
        self.catch_up = CatchUp()
        self._catch_up_subs: dict[str, _Reader] = {}   # topic -> its open transient-local reader (also in _subs)
        self.received = 0
        self.appending = bool(writer.previous_files)
        self._live_topics: set[str] = set()   # topics that got a sample in this session
        if self.appending:              # the writers' history repeats what the bag holds
            n = len(self.seen.load_bag_tail(writer.previous_files,
                                            exact_topics=frozenset(topics) - ts.HISTORY_TOPICS))
            print(f"[record] appending: the bag's last {self.seen.window_ns / 1e9:g} s of {n} topics loaded "
                  "(samples it holds are not written again)", flush=True)
        for name, typ in topics.items():
            writer.add_topic(name, typ)
            self._subs.append(self._subscribe(name, typ, adapt(self._contract(name), self._offers(name))))

    @staticmethod
    def _contract(topic: str) -> Request:
        """/clock best effort (matches any publisher); the others reliable; transient-local for the latched
        topics (the last status). The per-step topics' history is read by the catch-up readers only."""
        return Request(reliable=topic != "/clock", transient_local=topic in ts.TRANSIENT_LOCAL_TOPICS)

    def _publishers(self, topic: str) -> list:
        try:
            return self.node.get_publishers_info_by_topic(topic)
        except Exception:  # graph query failed (context closing): no change
            return []

    def _offers(self, topic: str) -> list[Offer]:
        from afr_hil_common.ros_qos import offer_of   # imports rclpy: not at module level
        return [offer_of(i) for i in self._publishers(topic)]

    def _subscribe(self, name: str, typ: str, req: Request, depth: int | None = None) -> "_Reader":
        from afr_hil_common.ros_qos import reader_qos
        # Depth: the DDS reader acknowledges a sample when it lands in its history (middleware thread), not
        # when Python takes it, so a deep reader history absorbs stalls of this process (GC, CPU contention,
        # chunk compression) -- with the contract's depth 100 a 0.5-1 s stall overwrote unread samples.
        qos = reader_qos(req, self.queue_depth if depth is None else depth)
        sub = self.node.create_subscription(ts.rclpy_class(typ), name, functools.partial(self._on_msg, name, typ),
                                            qos, raw=True)
        return _Reader(sub, name, typ, req)

    def _check_qos(self, now: float) -> None:
        """Replace a subscription that a publisher cannot match; retire replaced ones once their successor has
        matched every publisher (or after 10 s). Open and close the catch-up readers of the per-step topics."""
        from afr_hil_common.ros_qos import offer_of
        catching = {id(r) for r in self._catch_up_subs.values()}
        pending = {id(x) for r in self._retiring for x in (r.old, r.new)}   # replaced, or replacing, not matched
        for reader in list(self._subs):
            if id(reader) in catching or id(reader) in pending:
                continue
            offers = self._offers(reader.topic)
            weaker = step_down(reader.req, offers)
            if weaker is None:
                continue
            new = self._subscribe(reader.topic, reader.typ, weaker)
            self._subs.append(new)
            self._retiring.append(_Retiring(reader, new, now, len(offers)))
            print(f"[record] {reader.topic}: a publisher offers less than {reader.req.describe()}; now also "
                  f"subscribed {weaker.describe()} (samples a late reader misses from it are not in the bag)",
                  flush=True)
        for r in list(self._retiring):
            if r.new.sub.handle.get_publisher_count() >= r.publishers or now - r.since_s > 10.0:
                self._retire(r.old)
                self._retiring.remove(r)
        opened = []
        for name, typ in self.topics.items():
            # armed once the topic is live: a plant that has not published step 0 yet is still counting its
            # readers (min_state_readers), and a catch-up reader must not stand in for a missing peer
            if name not in ts.HISTORY_TOPICS or not (self.appending or name in self._live_topics):
                continue
            infos = self._publishers(name)
            offers = [offer_of(i) for i in infos]
            ids = [tuple(i.endpoint_gid) for i in infos]
            if self.catch_up.on_graph(name, now, ids, bool(offers) and all(o.transient_local and o.reliable
                                                                            for o in offers)):
                reader = self._subscribe(name, typ, Request(reliable=True, transient_local=True),
                                         depth=max(self.queue_depth, WRITER_DEPTH * (len(infos) + 1)))
                self._subs.append(reader)
                self._catch_up_subs[name] = reader
                opened.append(name)
        if opened:
            print(f"[record] new publisher(s) on {', '.join(opened)}: reading their writers' history", flush=True)
        for name, reader in list(self._catch_up_subs.items()):
            if self.catch_up.on_match_count(name, now, reader.sub.handle.get_publisher_count()):
                self._retire(reader)
                del self._catch_up_subs[name]

    def _retire(self, reader: "_Reader") -> None:
        """Take what ``reader`` still holds, then destroy its subscription."""
        self._drain(reader)
        self._subs = [r for r in self._subs if r is not reader]
        self.node.destroy_subscription(reader.sub)

    def _drain(self, reader: "_Reader") -> None:
        while True:
            got = _take(reader.sub)
            if got is None:
                return
            self._on_msg(reader.topic, reader.typ, *got)

    def _offer_publishers_qos(self, topic: str) -> None:
        """Before the topic is created in the bag: its QoS list = the publishers matched now (rosbag2's rule)."""
        try:
            infos = self.node.get_publishers_info_by_topic(topic)
        except Exception:  # graph query failed (context closing): keep the declared profile
            return
        profiles = []
        for i in infos:
            try:
                profiles += md.normalize_qos([_qos_dict_from_endpoint(i)])
            except (AttributeError, ValueError) as exc:  # a policy rosbag2 cannot name: leave that one out
                print(f"[record] {topic}: publisher QoS not recordable ({exc}); not listed", flush=True)
        if profiles:
            self.writer.set_offered_qos(topic, profiles)

    def _on_msg(self, topic: str, typ: str, data: bytes, info) -> None:
        if self.use_sim_time:
            log_ns = self.node.get_clock().now().nanoseconds
        else:
            log_ns = int(info.get("received_timestamp") or 0) or time.time_ns()
        pub_ns = int(info.get("source_timestamp") or 0) or log_ns
        if not self.seen.add(topic, pub_ns, data):   # history repeating the bag, or two subscriptions overlapping
            return
        self._live_topics.add(topic)
        if not self.writer.is_created(topic):
            self._offer_publishers_qos(topic)
        self.writer.write(topic, data, log_ns, pub_ns)
        self.received += 1
        try:
            self.tracker.add(topic, ts.step_of(typ, data))
        except Exception:  # a malformed payload must not stop the recording; it is still in the bag
            self.tracker.add(topic, None)

    def spin(self, duration_s: float = 0.0, stop=lambda: False, drain_idle_s: float = 0.5,
             drain_max_s: float = 60.0) -> None:
        """Take messages until ``stop()`` (or ``duration_s``), then drain what the middleware still holds.

        Messages are taken straight from the subscriptions (``take_message`` in a loop) instead of through
        ``Executor.spin_once``: the executor rebuilds its wait set for every callback, which limits a Python
        subscriber to ~1.7k messages/s -- less than a lockstep bench running faster than real time produces
        (11 topics x ~330 steps/s). Draining at the end matters for the same reason: at SIGINT the DDS
        reader may still hold queued samples.
        """
        from afr_hil_spin import stopped_by_shutdown
        t_end = time.monotonic() + duration_s if duration_s > 0 else None
        draining_since = None
        last_msg = time.monotonic()
        while True:
            n = 0
            if time.monotonic() >= self._next_qos_check:
                try:
                    self._check_qos(time.monotonic())
                except Exception as exc:   # a graph query or a subscription change must not stop the recording
                    if stopped_by_shutdown(exc, self.node.context):
                        return
                    print(f"[record] QoS check failed ({exc!r}); recording goes on", flush=True)
                self._next_qos_check = time.monotonic() + self.qos_check_s
            for reader in list(self._subs):
                for _ in range(1000):  # bounded so one busy topic cannot starve the others
                    try:
                        got = _take(reader.sub)
                    except Exception as exc:  # the context shut down (by a caller: signals are ours) ends it
                        if stopped_by_shutdown(exc, self.node.context):
                            return
                        raise
                    if got is None:
                        break
                    data, info = got
                    self._on_msg(reader.topic, reader.typ, data, info)
                    n += 1
            now = time.monotonic()
            if n:
                last_msg = now
            else:
                self.writer.tick()
            if draining_since is None and (stop() or (t_end is not None and now >= t_end)
                                           or not self.rclpy.ok(context=self.node.context)):
                draining_since = now
            if draining_since is not None and (now - last_msg >= drain_idle_s or now - draining_since >= drain_max_s):
                return
            if not n:
                time.sleep(0.005)   # batches of ~5 ms: fewer wake-ups; the writers keep 20 s of history

    def finish(self) -> dict:
        rep = self.tracker.report()
        rep["bag"] = str(self.writer.dir)
        rep["received_messages"] = self.received
        rep["duplicates_dropped"] = self.seen.dropped
        rep["duplicates_in_appended_bag"] = self.seen.dropped_in_bag
        for topic in self.topics:   # topics that got no message are listed with their publishers' QoS too
            if not self.writer.is_created(topic):
                self._offer_publishers_qos(topic)
        self.writer.close()
        if self.writer.previous_files:   # appended: the report covers every file (the crash gap included)
            whole = gaps.report_of_files([self.writer.dir / f.path for f in self.writer.files])
            whole.update(bag=rep["bag"], received_messages=rep["received_messages"], appended=True,
                         duplicates_dropped=rep["duplicates_dropped"],
                         duplicates_in_appended_bag=rep["duplicates_in_appended_bag"],
                         session={k: rep[k] for k in ("lossless", "union_first_step", "union_last_step")})
            rep = whole
        gaps.write_sidecar(self.writer.dir, rep)
        try:
            self.node.destroy_node()
        except Exception:
            pass
        return rep


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="afr-bench record", description="Record bench topics to a rosbag2 MCAP bag.")
    ap.add_argument("name", nargs="?", help="bag name (directory under --root) or a path containing '/'; "
                                            "default run_<date>_<time>")
    ap.add_argument("--root", type=Path, default=None, help="directory for bags (default <repo>/bags)")
    ap.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to record (default: all bench topics); "
                                                                 "NAME:pkg/msg/Type for non-bench topics")
    ap.add_argument("--exclude", nargs="+", metavar="TOPIC", default=[], help="topics not to record")
    ap.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd", help="chunk compression")
    ap.add_argument("--chunk-size", type=int, default=1024 * 1024, help="chunk size [bytes] (default 1 MiB)")
    ap.add_argument("--flush-interval-s", type=float, default=1.0,
                    help="close the open chunk at least this often [s]: data lost on a crash (default 1)")
    ap.add_argument("--max-bag-duration-s", type=float, default=0.0, help="split files after this span [s]")
    ap.add_argument("--max-bag-size", type=int, default=0, help="split files at this size [bytes]")
    ap.add_argument("--duration-s", type=float, default=0.0, help="stop after this wall time [s] (0: until signal)")
    ap.add_argument("--use-sim-time", action="store_true", help="log times from /clock instead of the system clock")
    ap.add_argument("--append", action="store_true",
                    help="continue the existing (closed or reindexed) bag NAME in a new split file")
    ap.add_argument("--queue-depth", type=int, default=10000,
                    help="subscription history depth per topic (stall buffer; default 10000 = 100 s at 100 Hz)")
    return ap


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        full_argv, argv = split_command_line("afr_bench_recorder", argv)
    except ValueError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2
    a = build_parser().parse_args(argv)
    try:
        if a.queue_depth < 1:
            raise ValueError(f"--queue-depth: must be >= 1, got {a.queue_depth}")
        topics = parse_topics(a.topics, a.exclude)
        opts = WriterOptions(compression=a.compression, chunk_size_bytes=a.chunk_size,
                             flush_interval_s=a.flush_interval_s, max_duration_s=a.max_bag_duration_s,
                             max_bytes=a.max_bag_size)
        name = a.name or datetime.now().strftime("run_%Y%m%d_%H%M%S")
        bag_dir = Path(name) if (os.sep in name or name.startswith(".")) else (a.root or default_bag_root()) / name
        writer = BagWriter(bag_dir, opts, custom_data={"recorder": "afr_bench.bag.recorder"}, append=a.append)
    except ValueError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # Own signal handling: SIGINT/SIGTERM only request a stop, so the context stays valid while the recorder
    # drains the samples the middleware still holds, closes the bag and writes the gap report.
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    rclpy.init(args=full_argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rec = None
    try:
        rec = Recorder(writer, topics, use_sim_time=a.use_sim_time, queue_depth=a.queue_depth)
        split = f" (appending: split {writer.files[-1].path})" if a.append else ""
        print(f"[record] recording {len(topics)} topic(s) to {bag_dir}{split}", flush=True)
        rec.spin(a.duration_s, stop=lambda: stop["flag"])
    finally:
        rep = rec.finish() if rec is not None else None
        if rep is None:
            writer.close()
        try:
            rclpy.try_shutdown()
        except Exception:
            pass
    print(f"[record] {rep['received_messages']} messages written to {bag_dir}", flush=True)
    for line in gaps.summary_lines(rep):
        print(f"[record] {line}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
