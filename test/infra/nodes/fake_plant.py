"""Test stand-in for the plant: publishes afr_hil_msgs/EcuSensors on /engine/sensors.

Modes
- ``lockstep`` (default): publish step k, wait for /plant/injector_cmd with step k, check it, publish k+1 — the
  plant side of the lockstep protocol. Exit 0 when all ``--steps`` were answered with
  fuel = MAF / ``--afr`` (within 1e-9 relative) by controller ``--controller``; exit 1 otherwise.
- ``burst``: after ``--wait-subscribers`` subscribers matched, publish ``--steps`` messages back to back, wait
  until the reliable writer has them acknowledged, exit 0.
- ``forever``: publish at ``--rate-hz`` until SIGINT/SIGTERM (exit 0).

MAF of step k is 2.0 + 0.1 * k [g/s] (known to the checker). With ``--repeat-every N`` the lockstep mode also
re-sends every N-th step with a different MAF (the answer must be the cached one for that step) and then the
previous step (a stale step: it must not be answered). Prints one JSON summary line prefixed ``RESULT``.
"""
import argparse
import json
import math
import sys
import time

import rclpy
import rclpy.executors
from rclpy.qos import QoSProfile, ReliabilityPolicy

from afr_hil_msgs.msg import EcuSensors, InjectorCommand

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def maf_of_step(k: int) -> float:
    return 2.0 + 0.1 * k


def sensors(k: int) -> EcuSensors:
    m = EcuSensors()
    m.header.stamp.sec = k // 100
    m.header.stamp.nanosec = (k % 100) * 10_000_000
    m.step = k
    m.dt_s = 0.01
    m.engine_speed_rpm = 850.0 + k
    m.manifold_pressure_kpa = 35.0
    m.manifold_temperature_k = 300.0
    m.mass_air_flow_g_s = maf_of_step(k)
    m.throttle_deg = 5.0
    m.lambda_sensor = 1.0
    return m


def wait_until(node, cond, timeout_s):
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=["lockstep", "burst", "forever"], default="lockstep")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--afr", type=float, default=14.7)
    ap.add_argument("--controller", default="stoich_ff")
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--wait-subscribers", type=int, default=1)
    ap.add_argument("--step-timeout", type=float, default=5.0)
    ap.add_argument("--match-timeout", type=float, default=20.0)
    ap.add_argument("--repeat-every", type=int, default=0)
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node("fake_plant")
    pub = node.create_publisher(EcuSensors, "/engine/sensors", QOS)
    answers = {}
    all_answers = []
    errors = []

    def on_cmd(msg: InjectorCommand):
        answers.setdefault(msg.step, msg)
        all_answers.append(msg)

    node.create_subscription(InjectorCommand, "/plant/injector_cmd", on_cmd, QOS)
    result = {"mode": args.mode}
    rc = 0
    try:
        if args.mode != "forever" or args.wait_subscribers > 0:
            if not wait_until(node, lambda: pub.get_subscription_count() >= args.wait_subscribers,
                              args.match_timeout):
                print(f"no subscriber matched within {args.match_timeout} s", flush=True)
                result["error"] = "match timeout"
                print("RESULT " + json.dumps(result), flush=True)
                return 1
        node.get_logger().info(f"{pub.get_subscription_count()} subscriber(s) matched, mode {args.mode}")
        if args.mode == "lockstep":
            # The answering side must also see our subscription before step 0 (no lost answer).
            wait_until(node, lambda: node.count_publishers("/plant/injector_cmd") >= 1, args.match_timeout)
            for k in range(args.steps):
                pub.publish(sensors(k))
                if not wait_until(node, lambda: k in answers, args.step_timeout):
                    errors.append(f"step {k}: no answer within {args.step_timeout} s")
                    break
                a = answers[k]
                want = maf_of_step(k) / args.afr
                if a.controller_name != args.controller:
                    errors.append(f"step {k}: controller_name {a.controller_name!r}")
                if not math.isclose(a.fuel_mass_flow_g_s, want, rel_tol=1e-9):
                    errors.append(f"step {k}: fuel {a.fuel_mass_flow_g_s} != {want}")
                if a.header.stamp.sec != k // 100 or a.header.stamp.nanosec != (k % 100) * 10_000_000:
                    errors.append(f"step {k}: stamp not copied")
                if args.repeat_every and k % args.repeat_every == 0 and k > 0:
                    n_before = len(all_answers)
                    again = sensors(k)
                    again.mass_air_flow_g_s = 99.0          # a recomputed answer would differ
                    pub.publish(again)
                    if not wait_until(node, lambda: len(all_answers) > n_before, args.step_timeout):
                        errors.append(f"step {k}: repeated step not answered")
                    elif all_answers[-1].step != k or all_answers[-1].fuel_mass_flow_g_s != a.fuel_mass_flow_g_s:
                        errors.append(f"step {k}: repeated step answered differently")
                    n_before = len(all_answers)
                    stale = sensors(k - 1)
                    stale.mass_air_flow_g_s = 77.0
                    pub.publish(stale)
                    wait_until(node, lambda: len(all_answers) > n_before, 0.3)
                    if len(all_answers) > n_before:
                        errors.append(f"step {k - 1}: stale step was answered")
            result.update(answered=len(answers), steps=args.steps, errors=errors[:5],
                          messages=len(all_answers))
            print(f"lockstep: {len(answers)}/{args.steps} steps answered, {len(errors)} error(s)", flush=True)
            rc = 0 if not errors and len(answers) == args.steps else 1
        elif args.mode == "burst":
            for k in range(args.steps):
                pub.publish(sensors(k))
            acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
            result.update(published=args.steps, acked=bool(acked))
            print(f"burst: published {args.steps}, all acked: {acked}", flush=True)
            rc = 0 if acked else 1
        else:
            k = 0
            period = 1.0 / args.rate_hz
            while True:
                pub.publish(sensors(k))
                if k % 20 == 0:
                    print(f"published step {k}", flush=True)
                k += 1
                end = time.monotonic() + period
                while time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=max(0.0, end - time.monotonic()))
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        rc = 0
    except Exception:
        if rclpy.ok():  # not the shutdown race (RCLError / pybind RuntimeError inside a take): a real error
            raise
        rc = 0
    print("RESULT " + json.dumps(result), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
