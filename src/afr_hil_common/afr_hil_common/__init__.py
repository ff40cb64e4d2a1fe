"""Shared base of the afr-hil bench (pure Python; rclpy only in :mod:`afr_hil_common.ros_qos`).

- :mod:`units`: SI <-> wire units (rpm, kPa, g/s);
- :mod:`sensors`: the ECU's view of the engine (:class:`Sensors`) and its wire form;
- :mod:`params`: the one ``{value, unit, source}`` YAML loader;
- :mod:`lockstep`: lockstep protocol and QoS constants shared by the nodes;
- :mod:`rt`: SCHED_FIFO from ``AFR_HIL_RT_PRIORITY`` (real-time runs).
"""
