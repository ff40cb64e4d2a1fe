"""drive_cycle_node over real DDS.

1. Lockstep protocol against an in-test plant stand-in (plant core + stoichiometric fuel): every step k is
   answered with throttle and load commands carrying step = k, a final VehicleState has cycle_finished, and
   the node exits 0.
2. ECE-15 with the real engine_plant_node and stoich_injector_node processes.
"""
import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
msgs = pytest.importorskip("afr_hil_msgs.msg")

pytestmark = pytest.mark.dds


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)


class FakePlant:
    """Publishes EngineState k, waits for both commands of step k, advances the plant core 10 ms."""

    def __init__(self, domain_id):
        import engine_plant_node.core as pc
        self.pc = pc
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("fake_plant", context=self.ctx)
        self.pub = self.node.create_publisher(msgs.EngineState, "/engine/state", _qos())
        self.thr, self.load, self.vehicle = {}, {}, []
        self.node.create_subscription(msgs.ThrottleCommand, "/plant/throttle_cmd",
                                      lambda m: self.thr.__setitem__(m.step, m), _qos())
        self.node.create_subscription(msgs.LoadCommand, "/plant/load_cmd",
                                      lambda m: self.load.__setitem__(m.step, m), _qos())
        self.node.create_subscription(msgs.VehicleState, "/vehicle/state", self.vehicle.append, _qos())
        self.params = pc.load_engine_params()
        self.sim = pc.EngineSim(self.params, speed_rpm=850.0)
        self.out = self.sim.advance(pc.EngineInputs(throttle_deg=8.58, fuel_inj_kg_s=0.0, load_mode="vehicle",
                                                    clutch_closed=False), 0.01)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def state_msg(self, k):
        m = msgs.EngineState()
        m.step = k
        m.time_s = k * 0.01
        m.engine_speed_rpm = self.out.speed_rpm
        m.brake_torque_nm = self.out.torque_brake_nm
        m.flags = int(self.out.flags)
        return m

    def run(self, n_steps, proc, timeout_s=60.0):
        deadline = time.monotonic() + timeout_s
        # wait for discovery: publish step 0 until answered
        k = 0
        last_pub = 0.0
        while k <= n_steps and time.monotonic() < deadline:
            if k not in self.thr or k not in self.load:
                if time.monotonic() - last_pub > (0.5 if k == 0 else 2.0):
                    self.pub.publish(self.state_msg(k))
                    last_pub = time.monotonic()
                self.executor.spin_once(timeout_sec=0.01)
                if proc.poll() is not None and (k not in self.thr):
                    break
                continue
            t, ld = self.thr[k], self.load[k]
            mode = {0: "torque", 1: "speed", 2: "vehicle"}[ld.mode]
            fuel = max(self.sim.sensors().maf_kg_s, 0.0) / 14.7
            self.out = self.sim.advance(self.pc.EngineInputs(
                throttle_deg=t.throttle_deg, fuel_inj_kg_s=fuel, load_mode=mode, load_torque_nm=ld.load_torque_nm,
                speed_setpoint_rad_s=ld.speed_rpm * math.pi / 30, extra_inertia_kg_m2=ld.extra_inertia_kg_m2,
                clutch_closed=ld.clutch_closed), 0.01)
            k += 1
            if k <= n_steps:
                self.pub.publish(self.state_msg(k))
                last_pub = time.monotonic()
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any(v.cycle_finished for v in self.vehicle):
            self.executor.spin_once(timeout_sec=0.05)
        return k

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def fake_plant(ros_domain_id):
    pytest.importorskip("engine_plant_node.core")
    fp = FakePlant(ros_domain_id)
    yield fp
    fp.close()


def test_lockstep_protocol_and_clean_exit(fake_plant, launch, node_cmd):
    """Success: 2 s constant-throttle scenario -> 201 answered steps with matching step numbers, the last
    VehicleState says cycle_finished, and the node exits 0 by itself."""
    proc = launch(node_cmd("drive_cycle_node", "drive_cycle_node", "--ros-args", "-p",
                           "scenario:=constant:throttle=20,load=40,duration=2"), name="drive_cycle_node")
    k = fake_plant.run(200, proc, timeout_s=60.0)
    assert k == 201, f"answered up to step {k}"
    assert all(fake_plant.thr[i].step == i and fake_plant.load[i].step == i for i in range(201))
    assert fake_plant.load[50].mode == msgs.LoadCommand.MODE_TORQUE and fake_plant.load[50].load_torque_nm == 40.0
    assert fake_plant.vehicle and fake_plant.vehicle[-1].cycle_finished
    assert proc.wait(timeout=15) == 0


@pytest.mark.slow
def test_ece15_over_dds_with_plant_stand_in_follows_band(fake_plant, launch, node_cmd):
    proc = launch(node_cmd("drive_cycle_node", "drive_cycle_node", "--ros-args", "-p", "scenario:=ece15"),
                  name="drive_cycle_node")
    k = fake_plant.run(19500, proc, timeout_s=600.0)
    assert k == 19501
    final = [v for v in fake_plant.vehicle if v.cycle_finished]
    assert final and final[-1].band_violations == 0
    assert final[-1].distance_m == pytest.approx(1014.6, rel=0.005)
    assert proc.wait(timeout=15) == 0


@pytest.mark.slow
def test_ece15_with_real_plant_and_stoich_injector(ros_domain_id, ros_env, launch, node_cmd):
    """The bench as deployed: engine_plant_node (lockstep) + stoich_injector_node + drive_cycle_node."""
    plant_cmd = node_cmd("engine_plant_node", "engine_plant_node")
    inj_cmd = node_cmd("engine_plant_node", "stoich_injector_node")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    node = rclpy.create_node("ece15_observer", context=ctx)
    states = []
    node.create_subscription(msgs.VehicleState, "/vehicle/state", states.append, _qos())
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        launch(plant_cmd, name="engine_plant_node")
        launch(inj_cmd, name="stoich_injector_node")
        dc = launch(node_cmd("drive_cycle_node", "drive_cycle_node", "--ros-args", "-p", "scenario:=ece15"),
                    name="drive_cycle_node")
        deadline = time.monotonic() + 900.0
        while time.monotonic() < deadline and not any(s.cycle_finished for s in states):
            ex.spin_once(timeout_sec=0.1)
            if dc.poll() is not None and not any(s.cycle_finished for s in states):
                for _ in range(20):
                    ex.spin_once(timeout_sec=0.05)
                break
        final = [s for s in states if s.cycle_finished]
        assert final, "no final VehicleState"
        assert final[-1].band_violations == 0
        assert dc.wait(timeout=15) == 0
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_realtime_mode_publishes_at_rate_and_exits(ros_domain_id, launch, node_cmd):
    """Realtime: without any plant (``plant_wait_s`` 0: do not wait for one) the node publishes from the wall
    clock at rate_hz (50 Hz here) for the scenario's duration, ends with cycle_finished and exits 0. The scenario
    lasts 6 s, not 3: the observer is matched only when discovery is done, which took 3 s in 3 of 10 runs here on
    2026-12-25 (old and new node)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    node = rclpy.create_node("rt_observer", context=ctx)
    thr, veh = [], []
    node.create_subscription(msgs.ThrottleCommand, "/plant/throttle_cmd", thr.append, _qos())
    node.create_subscription(msgs.VehicleState, "/vehicle/state", veh.append, _qos())
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        proc = launch(node_cmd("drive_cycle_node", "drive_cycle_node", "--ros-args", "-p", "mode:=realtime",
                               "-p", "rate_hz:=50.0", "-p", "plant_wait_s:=0.0",
                               "-p", "scenario:=constant:throttle=12,rpm=1500,duration=6"),
                      name="drive_cycle_node")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any(v.cycle_finished for v in veh):
            ex.spin_once(timeout_sec=0.05)
        assert proc.wait(timeout=15) == 0
        assert veh and veh[-1].cycle_finished, (len(thr), len(veh))
        assert len(thr) >= 50 and all(abs(m.throttle_deg - 12.0) < 1e-9 for m in thr)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_realtime_mode_is_clocked_by_the_plant_and_falls_back_to_its_clock(ros_domain_id, launch, node_cmd):
    """Realtime with a plant: nothing is published before the plant's first state (the profile waits for it);
    then every new /engine/state step is answered exactly once, with its step number and in order, however the
    states are timed (bursts, 25-ms gaps, a state sent twice, an older one late). When the plant goes quiet for
    ``plant_silence_s`` the wall clock publishes again (the newest state's step); a plant that restarts at step
    0 is answered afresh, each step once. Before the fix the node's own 100 Hz timer answered: the 25-ms gaps gave
    repeated steps, the bursts missing ones, and it published (and ran the profile) before the plant."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    node = rclpy.create_node("rt_plant", context=ctx)
    pub = node.create_publisher(msgs.EngineState, "/engine/state", _qos())
    thr, veh = [], []
    sub_thr = node.create_subscription(msgs.ThrottleCommand, "/plant/throttle_cmd", thr.append, _qos())
    sub_veh = node.create_subscription(msgs.VehicleState, "/vehicle/state", veh.append, _qos())
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_for(s):
        end = time.monotonic() + s
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=max(0.0, min(0.002, end - time.monotonic())))

    def state(k):
        m = msgs.EngineState()
        m.step, m.time_s, m.engine_speed_rpm, m.brake_torque_nm = k, k * 0.01, 1500.0, 20.0
        return m

    try:
        # plant_silence_s 0.8: a pause of this process between two states must not look like a silent plant
        proc = launch(node_cmd("drive_cycle_node", "drive_cycle_node", "--ros-args", "-p", "mode:=realtime",
                               "-p", "plant_silence_s:=0.8",
                               "-p", "scenario:=constant:throttle=12,rpm=1500,duration=120"), name="drive_cycle_node")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (pub.get_subscription_count() >= 1 and sub_thr.get_publisher_count()
                                                   >= 1 and sub_veh.get_publisher_count() >= 1):
            ex.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() >= 1 and sub_thr.get_publisher_count() >= 1, "never matched"
        spin_for(1.0)
        assert thr == [], f"published before the plant's first state: {[m.step for m in thr[:10]]}"
        gaps = (0.002, 0.025, 0.010, 0.0)
        for k in range(200):
            pub.publish(state(k))
            if k == 50:
                pub.publish(state(50))          # sent twice
            if k == 130:
                pub.publish(state(120))         # an older state, late
            spin_for(gaps[k % len(gaps)])
        spin_for(0.3)                           # under the 0.8 s silence limit
        answers = [m.step for m in thr]
        assert answers == list(range(200)), (
            f"{len(answers)} answers; repeated {sorted({s for s in answers if answers.count(s) > 1})[:10]}, "
            f"missing {sorted(set(range(200)) - set(answers))[:10]}")
        # the profile's clock is the plant's: the answer to step k is at k periods
        assert [round(v.time_s / 0.01) for v in veh[:200]] == list(range(200))
        spin_for(1.5)                           # the plant is quiet: the clock takes over after 0.8 s
        fallback = [m.step for m in thr[200:]]
        assert len(fallback) >= 30 and set(fallback) == {199}, fallback[:10]
        n2, v2 = len(thr), len(veh)
        for k in (*range(10), 15):              # a restarted plant; steps 10-14 never arrive
            pub.publish(state(k))
            spin_for(0.01)
        spin_for(0.3)
        after = [m.step for m in thr[n2:]]
        cut = max(i for i, s in enumerate(after) if s == 199) + 1 if 199 in after else 0
        assert after[cut:] == [*range(10), 15], after
        t = {v.step: v.time_s for v in veh[v2:] if v.step != 199}
        assert sorted(t) == [*range(10), 15] and round((t[15] - t[9]) / 0.01) == 6, t   # it advanced over 10-14
        assert proc.poll() is None
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
