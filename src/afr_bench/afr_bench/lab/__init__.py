"""Lab tools of the bench: in-process runs of the cores, off the ROS graph.

- :mod:`harness`: plant + input profile + controller in one process, with the lockstep schedule of the
  distributed bench (the reference for lockstep equality tests);
- :mod:`sim`: the harness adapted to per-step traces, and an in-process controller hand-over;
- :mod:`tune`, :mod:`train`: PID / fuzzy-PID gain tuning and NN training (``afr-bench tune|train``); their
  artefacts stay where the controller loads them (``afr_controller_node/config/controllers.yaml``,
  ``afr_controller_node/data/nn_weights.json``);
- :mod:`make_torque_map`: the drive cycle's steady-state torque map from the plant core;
- :mod:`calibrate_ecu` (+ :mod:`ident`): the ``ecu`` controller's calibration identified on the bench from
  sensor records only (``afr-bench calibrate-ecu``, docs/ECU_CALIBRATION.md);
- :mod:`fidelity`: the plant-vs-thesis fidelity report (``afr-bench fidelity``).

Unlike the node packages' cores, these may import every core (plant, controller, drive cycle).
"""
