# Mitsubishi 4G64 2.4 L (Sirius, SOHC 16V) mean-value model parameters.
# Every value: {value, unit, source}. "thesis" = the design source (table/appendix/equation named);
# "calibrated" values are reproduced by `python -m engine_plant_node.calibrate` (see docs/PLANT.md).
name: {value: "Mitsubishi 4G64 2.351 L", unit: "-", source: "thesis table 4.1 and appendix F"}
dt_s: {value: 0.001, unit: s, source: "physics step; explicit Euler stable with margin (manifold eigenvalue ~800 1/s at WOT)"}
load_torque_limit_nm: {value: 1000.0, unit: N m, source: "input clamp: 5x the engine's peak torque"}
extra_inertia_limit_kg_m2: {value: 200.0, unit: kg m^2, source: "input clamp: a 1380 kg car reflected in 1st gear is ~4.6 kg m^2"}

ambient:
  p_amb_pa: {value: 100000.0, unit: Pa, source: "appendix F Pamb = 1.0 bar"}
  t_amb_k: {value: 298.0, unit: K, source: "appendix F Tamb = 273+25"}
  r_air_j_kg_k: {value: 287.0, unit: J/(kg K), source: "appendix F R = 287e-5 bar m^3/(kg K)"}
  kappa: {value: 1.4, unit: "-", source: "appendix F k = 1.4"}

throttle:
  cd: {value: 0.7, unit: "-", source: "appendix F Cd = 0.7: full-open plate C_d on Athmax (C_d * MA of Eqs 3.4-3.5); part-open effective area via tc_values"}
  bore_m: {value: 0.050, unit: m, source: "calibrated: bore D chosen 50 mm; with shaft_m, Eq 3.3 reproduces appendix F Athmax = 1.753e-3 m^2"}
  shaft_m: {value: 0.004215, unit: m, source: "calibrated: shaft d solved so that Eq 3.3 area = appendix F Athmax"}
  theta0_deg: {value: 0.0, unit: deg, source: "calibrated: plate closes perpendicular to the bore; any theta0 > 0.1 deg idles above 900 rpm at 8.58 deg (see calibrate)"}
  theta_max_deg: {value: 90.0, unit: deg, source: "thesis 4.2.1: saturation 0..90 deg"}
  # Throttle characteristic TC(theta), Eq 3.6 (effective area C_d*A(theta) = cd * Athmax * TC(theta), Eq 3.4):
  # monotone PCHIP on these knots, Eq 3.2 shape below the first; `python -m engine_plant_node.calibrate` solves them.
  #   8.58 deg  0.011400  idle (6.5.1, FACT): Eq 3.2 area with C_d1 = C_d1(theta_max) (Cd 0.7 of appendix F)
  #  11.0  deg  0.050351  ASSUMPTION fig6_26 start 80 N m (6.6, speed unpublished) at 1400 rpm, the same 4.6.3 rule as
  #                       16 deg; equals 13 deg's knot (same load and speed), so TC is flat on 11-13 deg
  #  13.0  deg  0.050351  FACT (reading) fig4_29 80 N m at 1400 rpm: low ends of 4.6.3's 13-32 deg / 1400-3800 rpm
  #  16.0  deg  0.109268  ASSUMPTION fig6_27 start 150 N m (6.6, speed unpublished) at 1400 rpm (lowest 4.6.3 speed)
  #  22.0  deg  0.144241  FACT (reading) fig4_39 peak 70 N m at 3800 rpm: top of 4.6.3's range binds this level
  #  30..80 deg           Eq 3.2 area increments from 22 deg to theta_max (no data above 22 deg say otherwise)
  #  90.0  deg  1.0       Eq 3.6: TC(theta_max) = 1
  tc_knots_deg: {value: [8.58, 11.0, 13.0, 16.0, 22.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0], unit: deg, source: "calibrated: knot angles of TC (Eq 3.6): idle 8.58 (6.5.1), the 4.6.2/6.6 dyno-profile levels 11/13/16/22 deg, Eq 3.2 knots 30-80 deg, theta_max (see calibrate THROTTLE_TARGETS, docs/PLANT.md)"}
  tc_values: {value: [0.0114, 0.050351, 0.050351, 0.109268, 0.144241, 0.208035, 0.312313, 0.440833, 0.589617, 0.753854, 0.926131, 1.0], unit: "-", source: "calibrated: idle knot Eq 3.2 with Cd 0.7; 13 deg 80 N m at 1400 rpm and 22 deg 70 N m at 3800 rpm (thesis 4.6.3 range ends, FACT as read); 11 deg 80 N m and 16 deg 150 N m at 1400 rpm (6.6 repeats the 4.6 method: lowest speed of the 4.6.3 range, ASSUMED; 11 deg thereby equals 13 deg's knot, TC flat on 11-13 deg); 30-80 deg Eq 3.2 area increments; TC(90) = 1 (Eq 3.6)"}
  bypass_flow_kg_s: {value: 6.499e-05, unit: kg/s, source: "calibrated: idle-air bypass m_cal so that 8.58 deg idles unloaded at 850 rpm (6.5.1)"}
  bypass_t_cal_k: {value: 298.0, unit: K, source: "Eq 3.9 T0|cal = ambient"}
  bypass_p_cal_pa: {value: 100000.0, unit: Pa, source: "Eq 3.9 p0|cal = ambient"}
  pr_linear: {value: 0.98, unit: "-", source: "numerical: flow function linearised to 0 between p/p0 = 0.98 and 1 (infinite slope at 1)"}

manifold:
  v_man_m3: {value: 4.462e-3, unit: m^3, source: "appendix F Vis (intake manifold + surge tank)"}
  t_man_k: {value: 298.0, unit: K, source: "appendix F Tman = Tamb"}
  v_d_m3: {value: 2.351e-3, unit: m^3, source: "table 4.1 / appendix F Vm"}
  n_cyl: {value: 4, unit: "-", source: "table 4.1"}
  compression_ratio: {value: 9.0, unit: "-", source: "table 4.1"}
  p_exh_pa: {value: 105000.0, unit: Pa, source: "assumed: exhaust back pressure 5 kPa above ambient (Eq 3.20 P_e; not in the thesis)"}
  delta_t_intake_k: {value: 15.0, unit: K, source: "assumed: intake-air heating during induction (Eq 3.19 dT; not in the thesis)"}
  overlap_term_pa: {value: 0.0, unit: Pa, source: "Eq 3.20 overlap term neglected (m_ov not measurable, thesis 3.8)"}
  ve_peak_speed_rpm: {value: 3185.9, unit: rpm, source: "calibrated: least squares on full-load torque (T(2500)=204.9, peak at 2500, T(850)=160)"}
  ve_peak_factor: {value: 1.055, unit: "-", source: "calibrated: largest value keeping eta_vol <= 1 at ambient pressure (1/(s_m - y_m/p_amb), floored)"}
  ve_curv_low_per_krpm2: {value: 0.05142, unit: 1/krpm^2, source: "calibrated: full-load torque peak at 2500 rpm, 160 N m at 850 rpm (6.5.1)"}
  ve_curv_high_per_krpm2: {value: 0.01, unit: 1/krpm^2, source: "assumed: mild high-speed fall-off (eta_vol 0.93 at 5500 rpm); less fall-off cannot close the power gap"}
  ve_factor_min: {value: 0.3, unit: "-", source: "floor of the speed factor (below ~300 rpm the parabola is meaningless)"}

fuel:
  kappa_film: {value: 0.6, unit: "-", source: "appendix F kc = 0.6"}
  tau_film_s: {value: 0.3, unit: s, source: "appendix F tauf = 0.3"}
  afr_stoich: {value: 14.68, unit: "-", source: "appendix F AFRs = 14.68"}
  fuel_max_kg_s: {value: 0.012, unit: kg/s, source: "assumed injector capacity: ~1.5x full-load stoichiometric fuel at 5500 rpm"}

torque:
  ti: {value: [-42.65, 14.66, -0.07, 517.68, -64.42], unit: "N m; n in krpm, m_ac in g/cyl/cycle", source: "appendix F ti1..ti5 (Eq 3.33)"}
  is: {value: [1.00437, -0.00071, 0.00022], unit: "-; dSA in deg", source: "appendix F is1..is3 (Eq 3.34; is3 read as curvature magnitude)"}
  m: {value: [30.0, 13.95, -3.612, -97.98, 25.02], unit: "deg BTDC", source: "appendix F m1..m5 (Eq 3.36)"}
  ma: {value: [-0.10199, -29.01236, 29.20847], unit: "deg", source: "appendix F ma1..ma3 (Eq 3.38)"}
  i: {value: [-0.49075, 3.41934, -1.93008], unit: "-", source: "appendix F i1..i3 (Eq 3.39)"}
  fp: {value: [19.714, -3.4751, 2.3947, 72.84, -26.66], unit: "N m; n in krpm, m_ac in g", source: "appendix F fp1..fp5 (Eq 3.40)"}
  lambda_burn_min: {value: 0.6, unit: "-", source: "rich misfire limit (Fig 3.3: AFR ~ 9); the quadratic is meaningless beyond"}
  lambda_burn_max: {value: 1.6, unit: "-", source: "lean misfire limit (Fig 3.3: AFR ~ 23.5); I_a/f of Eq 3.39 reaches ~0.1 there"}

delays:
  intake_to_torque_deg: {value: 590.0, unit: deg crank, source: "appendix F tideal = 590"}
  spark_to_torque_deg: {value: 74.0, unit: deg crank, source: "appendix F tSA = 74"}
  fuel_to_torque_deg: {value: 277.0, unit: deg crank, source: "appendix F taf = 277"}
  friction_delay_deg: {value: 0.0, unit: deg crank, source: "not given in appendix F: friction follows the current speed and charge"}
  lambda_intake_deg: {value: 180.0, unit: deg crank, source: "Eq 3.49: intake stroke"}
  lambda_combustion_deg: {value: 360.0, unit: deg crank, source: "Eq 3.49: compression + expansion strokes"}
  lambda_exhaust_deg: {value: 180.0, unit: deg crank, source: "Eq 3.49: exhaust stroke to the sensor"}
  sensor_tau_s: {value: 0.1, unit: s, source: "first-order response of a wide-band sensor after the Eq 3.49 transport delay (thesis gives no value): UEGO time constant 50-100 ms 'depending on the engine running conditions' (Fast response air-to-fuel ratio measurements using a novel device based on a wide band lambda sensor, Meas. Sci. Technol.), upper end; the shared model afr_hil_common.lambda_sensor_model"}
  delay_min_speed_rpm: {value: 300.0, unit: rpm, source: "numerical: delays are evaluated at >= 300 rpm (bounded buffers)"}

crankshaft:
  i_eff_kg_m2: {value: 0.3, unit: kg m^2, source: "appendix F Ieff = 0.3"}
  speed_max_rpm: {value: 7500.0, unit: rpm, source: "limited integrator (Fig 4.14): mechanical ceiling"}
  dyno_speed_tau_s: {value: 0.05, unit: s, source: "assumed dyno speed-loop time constant (constant-speed mode, 4.6.2.2)"}

sensor:
  lambda_min: {value: 0.8, unit: "-", source: "thesis 3.5.3: lambda 0.8..1.3 controllable range"}
  lambda_max: {value: 1.3, unit: "-", source: "thesis 3.5.3"}

special:
  idle_governor_enabled: {value: true, unit: "-", source: "the ECU's idle-air valve (PI governor + closed-throttle dashpot) kept in the plant because the AFR bench exposes no air actuator; set false when a real ECU drives the engine (it owns the IAC)"}
  idle_floor_rpm: {value: 800.0, unit: rpm, source: "idle governor floor just below the 850 rpm natural idle (6.5.1; thesis 4.5.1 saturation)"}
  idle_throttle_deg: {value: 8.58, unit: deg, source: "thesis 6.5.1 idle throttle; IAC feedforward keeps this plate area when the throttle closes (dashpot)"}
  idle_gov_kp_per_rpm: {value: 0.0005, unit: 1/rpm, source: "tuned: 10 N m at idle held with < 40 rpm ripple (faster gains limit-cycle through the 590 deg delay)"}
  idle_gov_ki_per_rpm_s: {value: 0.0003, unit: 1/(rpm s), source: "tuned with kp: removes the idle droop under load"}
  idle_gov_max_flow_kg_s: {value: 0.004, unit: kg/s, source: "IAC valve capacity: ~1.2x the 850 rpm idle air, so the closed-throttle dashpot can replace the 8.58 deg plate"}
  protection_rpm: {value: 7000.0, unit: rpm, source: "engine-protection overspeed trip of the bench (thesis Fig 4.22 case 1: the simulation package stops above the maximum engine speed; here fuel off + FLAG_REV_LIMIT instead of a stop): above the ECU's 6500 rpm limiter, below the 7500 rpm integrator ceiling"}
  protection_hyst_rpm: {value: 500.0, unit: rpm, source: "assumed: fuel back once the speed is well inside the ECU limiter band (6500 rpm)"}
  stall_rpm: {value: 350.0, unit: rpm, source: "below this the engine cannot sustain combustion"}
  restart_rpm: {value: 450.0, unit: rpm, source: "a motored engine fires again above this"}
