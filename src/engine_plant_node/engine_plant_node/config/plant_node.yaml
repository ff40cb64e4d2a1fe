# ROS parameters of engine_plant_node (use: --ros-args --params-file <this file>).
engine_plant:
  ros__parameters:
    engine_file: ""              # "" = packaged config/4g64.yaml
    mode: lockstep               # lockstep | realtime
    dyno_mode: torque            # load mode until the first LoadCommand: torque | speed | vehicle
    physics_dt_s: 0.0            # 0 = the engine file's dt_s (1 ms)
    publish_rate_hz: 100.0       # control / publish rate [Hz]
    initial_speed_rpm: 850.0
    initial_throttle_deg: 8.58
    initial_load_nm: 0.0
    watchdog_steps: 10           # steps without an injector command before the stoichiometric fallback
    injector_timeout_s: 0.25     # lockstep: wait for the injector command of a step [s]
    republish_s: 2.0             # lockstep: re-publish a step nobody answered [s]
    wait_for_peers_s: 15.0
    min_state_readers: 1         # lockstep: matched /engine/state readers needed before step 0
    min_sensors_readers: 1       # lockstep: matched /engine/sensors readers needed before step 0
    duration_s: 0.0              # 0 = until shut down
    spark_at_mbt: true
    spark_advance_deg: 15.0
    diagnostics_every_steps: 100
