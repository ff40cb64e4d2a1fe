# Controller parameters (afr_controller_node). Every leaf: {value, unit, source}.
# Sections: feedforward (ECU calibration, shared), pid, fuzzy (fuzzy-PID scheduling on top of pid), nn.
feedforward:
  displacement_m3: {value: 2.351e-3, unit: m^3, source: "4G64 workshop manual, thesis Table 4.1"}
  n_cylinders: {value: 4, unit: "-", source: "thesis Table 4.1"}
  ve_slope: {value: 0.961, unit: "-", source: "s_m of Eq 3.16; Hendricks & Sorenson SAE 900616 mean-value coefficient (ECU estimate, not the plant's)"}
  ve_offset_pa: {value: 4220.0, unit: Pa, source: "y_m of Eq 3.16 (0.0422 bar); same source"}
  gas_constant_j_kg_k: {value: 287.0, unit: J/(kg K), source: "dry air"}
  afr_stoich: {value: 14.68, unit: "-", source: "appendix F AFRs = 14.68: the fuel the lambda sensor is calibrated for (lambda_d = AFR_d / AFR_s)"}
  desired_afr: {value: 14.7, unit: "-", source: "thesis 5.2 default; use 14.664 for the catalyst tests (6.6)"}
  desired_afr_speed_rpm: {value: [], unit: rpm, source: "optional AFR_d(N_e) schedule (Fig 5.1); empty = constant"}
  desired_afr_table: {value: [], unit: "-", source: "AFR_d at desired_afr_speed_rpm"}
  fuel_min_kg_s: {value: 0.0, unit: kg/s, source: "injector closed"}
  fuel_max_kg_s: {value: 0.012, unit: kg/s, source: "4 injectors ~3 g/s each; above the 99 kW full-load need"}
  film_comp_gain: {value: 0.0, unit: "-", source: "wall-wetting (X-tau inverse) compensation, off as in the thesis's controllers; 1 = full"}
  film_fraction_est: {value: 0.6, unit: "-", source: "ECU's X: appendix F kc = 0.6 (identified on the 4G64)"}
  film_tau_est_s: {value: 0.3, unit: s, source: "ECU's tau: appendix F tauf = 0.3 s"}
pid:
  # thesis P=35.75, I=156.5, D=1 map (pid.py docstring, ff_ref = 5.298 g/s at 50 deg/130 N m) to
  # Kp=0.0992, Ki=0.4342 1/s, Kd=0.00277 s: settles the step test in 6.2 s and idles 3 % off after 8 s.
  kp: {value: 1.6790, unit: "-", source: "`tune` (differential evolution, seed 1) on the 5.3.3 step test: settles in 1.43 s"}
  ki_per_s: {value: 9.6381, unit: 1/s, source: "`tune`, seed 1"}
  kd_s: {value: 0.06904, unit: s, source: "`tune`, seed 1"}
  derivative_tau_s: {value: 0.05, unit: s, source: "derivative low-pass (thesis 5.3.1 first-order filter), 5 control periods"}
  u_min: {value: -0.35, unit: "-", source: "trim limit: remove at most 35 % of the base fuel"}
  u_max: {value: 0.35, unit: "-", source: "trim limit: add at most 35 % of the base fuel"}
fuzzy:
  quant_e: {value: 8.6, unit: 1/AFR, source: "thesis 5.5.3: k_e = 3/0.35"}
  quant_ec: {value: 10.0, unit: s/AFR, source: "thesis 5.5.3: k_ec = 3/0.3"}
  scale_kp: {value: 0.0017, unit: "-", source: "output scale factor (5.5.3, value not published): `tune --controller fuzzy_pid`, seed 1"}
  scale_ki_per_s: {value: 0.4563, unit: 1/s, source: "`tune --controller fuzzy_pid`, seed 1"}
  scale_kd_s: {value: 0.00961, unit: s, source: "`tune --controller fuzzy_pid`, seed 1"}
  ec_filter_tau_s: {value: 0.05, unit: s, source: "low-pass on de/dt (derivative block of Fig 5.20)"}
  surface_step: {value: 0.1, unit: "universe units", source: "grid of the precomputed control surface (5.5.2)"}
nn:
  weights: {value: nn_weights.json, unit: file, source: "shipped artefact in afr_controller_node/data (`train` command)"}
  handover_tau_s: {value: 0.5, unit: s, source: "bumpless take-over offset decay"}
  output_min: {value: -0.35, unit: "-", source: "same trim limits as the PID"}
  output_max: {value: 0.35, unit: "-", source: "same trim limits as the PID"}
  trim_ki_per_s: {value: 0.1, unit: 1/s, source: "adaptive trim (core/nn.py), chosen on this plant: 1.0/s made a +-6 % limit cycle at idle (850 rpm, longest sensor delay); 0.3/s learned the network's own 2 % offset at the 5.3.3 step test's first point and carried it past the step (settling 6.4 s); 0.1/s (time constant ~10 s): idle within 1 %, step settling 0.72 s as without trim"}
  trim_limit: {value: 0.2, unit: "-", source: "chosen: within the +-0.35 correction range; a larger fuel-path error is a fault, not a trim"}
ecu_functions:
  # ECU base functions in front of every controller kind (core/ecu_functions.py): overrun fuel cut-off and rev
  # limiter moved here from the plant (a real ECU decides them; the plant only reports a zero fuel command).
  fuel_cut_enabled: {value: true, unit: "-", source: "thesis Fig 4.22 case 5: overrun fuel cut-off 'according to the standard in modern fuel injection control systems'"}
  closed_throttle_deg: {value: 1.0, unit: deg, source: "carried over from the plant (special.fuel_cut_throttle_deg): Fig 4.22 case 5, overrun = throttle closed"}
  throttle_hyst_deg: {value: 0.5, unit: deg, source: "assumed: small band so that sensor-level throttle noise at the closed stop does not end a cut; no published value found"}
  cut_entry_rpm: {value: 1500.0, unit: rpm, source: "carried over from the plant (special.fuel_cut_on_rpm, typical overrun cut-off threshold); rusEFI test_fuelCut coastingFuelCutRpmHigh = 1500"}
  cut_entry_delay_s: {value: 0.2, unit: s, source: "Vector DYNA4 3.0 passenger-car database, BasicEngineControlModules/FuelCutoff: FuelCutoffTimeConst = 0.2 s 'time constant for fuel cut-off activation' (GitHub GjermundOstensvig/VehicleStateObserver); Link ECU help example uses 0.5 s, which here turns the NEDC's 1.48 s pre-downshift overruns into 0.98 s cuts (bench/driver_quality.py)"}
  cut_exit_rpm: {value: 1200.0, unit: rpm, source: "Toyota 1ZZ-FE (Pontiac Vibe 1.8 L) service manual, Fuel Cutoff: 'fuel injection starts again when the engine speed decreases to less than 1,200 RPM'"}
  resume_hold_s: {value: 0.5, unit: s, source: "Eq 3.49 transport delay 720 deg crank = 0.11 s at 1100 rpm plus ~3 time constants of a 0.1 s wide-band sensor lag (datasheet range 50-100 ms), rounded up: the sensor still reads the cut's lean exhaust"}
  resume_enrichment: {value: 0.0, unit: "-", source: "off for the thesis controllers; production ECUs enrich briefly after a cut to purge the catalyst's stored oxygen (Nissan/Infiniti service manual, Deceleration Fuel Shutoff Control)"}
  rev_limiter_enabled: {value: true, unit: "-", source: "ECU rev limiter (moved from the plant)"}
  rev_limit_rpm: {value: 6500.0, unit: rpm, source: "carried over from the plant (special.rev_limit_rpm): 4G64 red line"}
  rev_limit_hyst_rpm: {value: 200.0, unit: rpm, source: "carried over from the plant (special.rev_limit_hyst_rpm): limiter hysteresis"}
