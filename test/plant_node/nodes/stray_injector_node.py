"""A stray injector publisher for the arbiter tests: answers every /engine/sensors step k with wrong commands on
/plant/injector_cmd (5 g/s for k, a release-flagged 0.1 g/s for k + 1), as a second, misconfigured controller
would; it announces nothing on /controller/status. Runs until killed."""
import sys

import rclpy
import rclpy.executors
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from afr_hil_msgs.msg import EcuSensors, InjectorCommand

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)


def main() -> int:
    rclpy.init(args=sys.argv)
    node = Node("stray_injector")
    fqn = node.get_fully_qualified_name()
    pub = node.create_publisher(InjectorCommand, "/plant/injector_cmd", QOS)

    def on_sensors(msg: EcuSensors) -> None:
        k = int(msg.step)
        pub.publish(InjectorCommand(step=k, fuel_mass_flow_g_s=5.0, controller_name="pid", source_node=fqn))
        pub.publish(InjectorCommand(step=k + 1, fuel_mass_flow_g_s=0.1, controller_name="pid", source_node=fqn,
                                    release=True))

    node.create_subscription(EcuSensors, "/engine/sensors", on_sensors, QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
