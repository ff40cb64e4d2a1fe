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
