# The README's main demo (`afr-bench demo` / scripts/demo.sh -> afr_bench.experiments.demo:main):
# ECE-15 with the vehicle (table 4.2, regulation gears), the 4G64 plant in lockstep, the tuned PID controller
# (active) and a fuzzy-PID controller (standby, tracking the applied command), the catalyst, and the recorder --
# each its own OS process on its own ROS domain. Halfway (step 9750 = 97.5 s) the `swap` node switches the active
# controller live to the fuzzy PID through the controllers' switch service (as `afr-bench switch` does). At the
# end the demo writes the report (figures + metrics) under out/demo/ and prints where bag and report are.
#
# `afr-bench up scenarios/demo_cycle.yaml` also runs this bench as is (no final report; the recorder starts first
# and the plant after a delay so that the bag holds step 0); the demo reads the nodes' parameters from here.
name: demo_cycle
description: ECE-15, plant + vehicle + PID (active) + fuzzy PID (standby) + catalyst + recorder; live swap at 97.5 s
nodes:
  - name: recorder
    cmd: [python, -m, afr_bench.bag.recorder, bags/demo_cycle_up, --compression, lz4]
  - name: catalyst
    pkg: catalyst_node
    exe: catalyst_node
  - name: pid_ctrl
    pkg: afr_controller_node
    exe: afr_controller_node
    parameters: {controller: pid, autostart: activate, desired_afr: 14.7}
  - name: fuzzy_ctrl
    pkg: afr_controller_node
    exe: afr_controller_node
    parameters: {controller: fuzzy_pid, autostart: configure, desired_afr: 14.7}
  - name: drive_cycle
    pkg: drive_cycle_node
    exe: drive_cycle_node
    parameters: {scenario: ece15, mode: lockstep}
  - name: engine_plant
    pkg: engine_plant_node
    exe: engine_plant_node
    parameters: {mode: lockstep, duration_s: 195.0}
    start_delay_s: 5.0
  - name: swap
    cmd: [python, -m, afr_controller_node.switch, /fuzzy_ctrl, --at-step, "9750", --timeout, "600"]
    start_delay_s: 6.0
end:
  node: drive_cycle        # the input node exits 0 at the end of the cycle
  timeout_s: 600
  shutdown_timeout_s: 10
