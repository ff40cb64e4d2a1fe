# The README's main demo (`afr-bench demo` / scripts/demo.sh -> afr_bench.experiments.demo:main):
# ECE-15 with the vehicle (table 4.2, regulation gears), the 4G64 plant in lockstep, the tuned PID controller
# (active), the production-style `ecu` controller and the NN (standby, tracking the applied command), the
# catalyst, and the recorder -- each its own OS process on its own ROS domain. At 70 s (step 7000, 32 km/h
# cruise) the `swap1` node switches the active controller live to the ecu, at 150 s (step 15000, 50 km/h cruise)
# `swap2` to the NN, through the controllers' switch service (as `afr-bench switch` does; the demo sends the
# second request after the first swap is done). At the end the demo checks both swaps in the bag (exact steps,
# one command per step, command change and lambda over each switch step) and writes the report under out/demo/.
#
# `afr-bench up scenarios/demo_cycle.yaml` also runs this bench as is (no final report; the recorder starts first
# and the plant after a delay so that the bag holds step 0; both swap requests are sent at once there, so only
# the first is certain); the demo reads the nodes' parameters from here.
name: demo_cycle
description: ECE-15, plant + vehicle + PID (active) + ecu and NN (standby) + catalyst + recorder; live swaps PID -> ecu at 70 s, ecu -> NN at 150 s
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
  - name: ecu_ctrl
    pkg: afr_controller_node
    exe: afr_controller_node
    parameters: {controller: ecu, autostart: configure, desired_afr: 14.7}
  - name: nn_ctrl
    pkg: afr_controller_node
    exe: afr_controller_node
    parameters: {controller: nn, autostart: configure, desired_afr: 14.7}
  - name: drive_cycle
    pkg: drive_cycle_node
    exe: drive_cycle_node
    parameters: {scenario: ece15, mode: lockstep}
  - name: engine_plant
    pkg: engine_plant_node
    exe: engine_plant_node
    parameters: {mode: lockstep, duration_s: 195.0}
    start_delay_s: 5.0
  - name: swap1
    cmd: [python, -m, afr_controller_node.switch, /ecu_ctrl, --at-step, "7000", --timeout, "600"]
    start_delay_s: 6.0
  - name: swap2
    cmd: [python, -m, afr_controller_node.switch, /nn_ctrl, --at-step, "15000", --timeout, "600"]
    start_delay_s: 8.0
end:
  node: drive_cycle        # the input node exits 0 at the end of the cycle
  timeout_s: 600
  shutdown_timeout_s: 10
