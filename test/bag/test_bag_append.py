"""Appending to a bag (the recorder's ``--append``, a recorder restarted after a crash; bench/chaos.py): a bag
written, SIGKILLed, repaired with ``reindex`` and continued by a second writer in a new split file.

Success: the continued bag reads through every reader (rosbags Reader + AnyReader, mcap; interop_check) with
every message of both sessions, the topics keep the first session's QoS records, the new file is the next split
index, and appending refuses (clear ValueError) a bag that has no metadata.yaml or whose files metadata.yaml does
not list (not yet reindexed).
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from afr_bench.bag import metadata as md
from afr_bench.bag import reindex as RX
from afr_bench.bag.gaps import report_of_files
from afr_bench.bag.writer import BagWriter, WriterOptions

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bagtest_util import DT_NS, T0_NS, TOPIC_MAKERS, sigkill_writer  # noqa: E402
from interop_check import check  # noqa: E402

INJ = "/plant/injector_cmd"
QOS2 = [md.qos_profile(), md.qos_profile(transient_local=True, depth=10)]

def _killed_bag(bag: Path) -> None:
    sigkill_writer(bag, ready_at=301, kill_after_s=0.3)   # killed 0.3 s after step 300, still writing


def test_append_after_sigkill_and_reindex(tmp_path):
    bag = tmp_path / "chaos"
    _killed_bag(bag)
    with pytest.raises(ValueError, match="reindex"):
        BagWriter(bag, append=True)          # crashed, not repaired: refused with the remedy
    RX.reindex(bag, log=lambda s: None)
    first = check(bag)["Reader"]
    n1 = first["/plant/throttle_cmd"]
    assert n1 > 300
    w = BagWriter(bag, WriterOptions(max_duration_s=1.0), append=True)
    for t, (typ, _) in TOPIC_MAKERS.items():
        w.add_topic(t, typ)
    assert w.set_offered_qos(INJ, [md.qos_profile(depth=5)]) is False   # the first session's record stays
    k0 = n1 + 400                            # 400 steps lost while no recorder ran
    for k in range(k0, k0 + 250):
        for j, (t, (_, make)) in enumerate(TOPIC_MAKERS.items()):
            w.write(t, make(k), T0_NS + k * DT_NS + j * 1000)
    w.close()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"][0] == "chaos_0.mcap" and info["relative_file_paths"][1] == "chaos_1.mcap"
    assert len(info["relative_file_paths"]) >= 3            # 250 steps at 100 Hz, split every 1 s
    got = check(bag)
    assert got["Reader"]["/plant/throttle_cmd"] == n1 + 250
    assert got["AnyReader"]["/plant/throttle_cmd"] == n1 + 250
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in info["topics_with_message_count"]}
    assert qos[INJ] == md.normalize_qos(QOS2)
    rep = report_of_files([bag / p for p in info["relative_file_paths"]])
    th = rep["topics"]["/plant/throttle_cmd"]
    assert not rep["lossless"] and th["missing_ranges"] == [[n1, k0 - 1]] and th["missing_steps"] == k0 - n1


def test_append_refuses_unlisted_files(tmp_path):
    bag = tmp_path / "b"
    w = BagWriter(bag)
    typ, make = TOPIC_MAKERS["/plant/throttle_cmd"]
    w.add_topic("/plant/throttle_cmd", typ)
    w.write("/plant/throttle_cmd", make(0), T0_NS)
    w.close()
    (bag / "b_1.mcap").write_bytes((bag / "b_0.mcap").read_bytes())   # a file metadata.yaml does not list
    with pytest.raises(ValueError, match="reindex"):
        BagWriter(bag, append=True)
    with pytest.raises(ValueError, match="no metadata.yaml"):
        BagWriter(tmp_path / "missing", append=True)
