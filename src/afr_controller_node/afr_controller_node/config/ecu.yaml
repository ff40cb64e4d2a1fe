# Design parameters of the `ecu` controller (afr_controller_node.core.ecu.params.EcuParams). Every leaf: {value, unit, source}.
# Identified values (ve / film maps, manifold volume, sensor delay) are in ecu_calibration.yaml, not here.
ecu:
  injection_delay_s: {value: 0.0, unit: s, source: "design: on this bench the fuel of step k meets the air of the same zero-order-hold step [t_k, t_k + dt)"}
  air_window_s: {value: 0.01, unit: s, source: "design: mean port air over one control step (10 ms), the interval the command is held; its centre is the dt/2 horizon"}
  map_correction_gain: {value: 1.0, unit: "-", source: "design: the MAP sensor is fast and accurate, the observer is reset to it every step (lower for a noisy MAP)"}
  ambient_pressure_pa: {value: 100000.0, unit: Pa, source: "design: 1 bar upstream of the throttle for the held-throttle MAF(p) slope (a production ECU reads its barometric sensor; the bench's sensors carry none); 0 = MAF held"}
  st_tau_per_delay: {value: 1.0, unit: "-", source: "design: short-term trim time constant = 1x the mean sensor delay (dead time + lag); the estimator has no delay inside its loop, so it cannot oscillate"}
  st_tau_min_s: {value: 0.1, unit: s, source: "design: floor, 10 control steps (averages the per-step model timing errors)"}
  st_low_load_pa: {value: 30000.0, unit: Pa, source: "design: below ~0.3 bar MAP (idle/overrun) the exhaust is slow and the model ratio noisier"}
  st_low_load_factor: {value: 2.0, unit: "-", source: "design: half the trim rate at and below st_low_load_pa"}
  st_limit: {value: 0.25, unit: "-", source: "design: short-term trim authority +-25 %"}
  lt_speed_axis_rpm: {value: [800.0, 1500.0, 2500.0, 3500.0, 4500.0, 6000.0], unit: rpm, source: "design: idle to red line, cells ~1000 rpm apart"}
  lt_map_axis_pa: {value: [20000.0, 30000.0, 40000.0, 50000.0, 60000.0, 70000.0, 80000.0, 90000.0, 100000.0], unit: Pa, source: "design: overrun to wide-open MAP, 10 kPa cells (ve errors change fastest with load)"}
  lt_tau_s: {value: 3.0, unit: s, source: "design: long-term trims absorb the short-term trim over ~3 s of running in a cell (30x the short-term loop)"}
  lt_limit: {value: 0.25, unit: "-", source: "design: long-term trim authority +-25 % per cell (a larger error is a fault, not an adaptation)"}
  total_limit: {value: 0.35, unit: "-", source: "design: same total authority as the PID's trim (+-35 %)"}
  trims_path: {value: "", unit: file, source: "design: no persistence by default; a path keeps the long-term trims between runs"}
  model_lambda_min: {value: 0.8, unit: "-", source: "sensor range low (thesis 3.5.3): outside it the comparison is not trusted"}
  model_lambda_max: {value: 1.3, unit: "-", source: "sensor range high (thesis 3.5.3)"}
  handover_tau_s: {value: 0.3, unit: s, source: "design: take-over offset decays over ~3 sensor delays at mid speed"}
