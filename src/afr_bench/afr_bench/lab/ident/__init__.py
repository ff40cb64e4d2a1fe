"""Identification of the ECU calibration on the bench (``afr-bench calibrate-ecu``, afr_bench.lab.calibrate_ecu).

- :mod:`excite`: the excitation tests (dyno speed mode, throttle and open-loop fuel schedules) and the sensor
  record they leave: only what an ECU and a test-cell operator see (sensors + the ECU's own fuel commands);
- :mod:`maps`: steady volumetric efficiency, bilinear least-squares maps, the manifold volume;
- :mod:`film`: the ECU's X-tau film + lambda sensor model and its least-squares fit;
- :mod:`compare`: identified vs plant values (the only module here that reads the plant's parameters).

Data-sheet values (not identified): displacement, the gas constant of air and the fuel's stoichiometric AFR.
"""

DISPLACEMENT_M3 = 2.351e-3   # Mitsubishi 4G64 data sheet: 2351 cm^3
GAS_CONSTANT_J_KG_K = 287.0  # dry air, textbook value
AFR_STOICH = 14.68           # gasoline stoichiometric AFR (fuel data sheet), the lambda sensor's reference
