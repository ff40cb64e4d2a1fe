"""Engine parameters: frozen, validated dataclasses loaded from YAML.

Every YAML leaf is ``{value: ..., unit: ..., source: ...}`` (a bare number is accepted too). The physics kernels
take a packed float64 vector (:func:`pack`) so that numba can compile them; the dataclasses are the one place
where names, units and validation live.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml


def _check(name: str, value: float, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ValueError(f"{name}: {value} is below its allowed minimum {lo}")
    if hi is not None and value > hi:
        raise ValueError(f"{name}: {value} is above its allowed maximum {hi}")


@dataclass(frozen=True)
class AmbientParams:
    p_amb_pa: float          # ambient (throttle upstream stagnation) pressure [Pa]
    t_amb_k: float           # ambient temperature [K]
    r_air_j_kg_k: float      # gas constant of air [J/(kg K)]
    kappa: float             # ratio of specific heats [-]

    def validate(self) -> None:
        _check("ambient.p_amb_pa", self.p_amb_pa, 50e3, 120e3)
        _check("ambient.t_amb_k", self.t_amb_k, 230.0, 330.0)
        _check("ambient.r_air_j_kg_k", self.r_air_j_kg_k, 280.0, 295.0)
        _check("ambient.kappa", self.kappa, 1.2, 1.45)


@dataclass(frozen=True)
class ThrottleParams:
    cd: float                    # discharge coefficient [-]
    bore_m: float                # throttle bore diameter D [m]
    shaft_m: float               # throttle shaft diameter d [m]
    theta0_deg: float            # plate angle at closed position (minimum leakage) [deg]
    theta_max_deg: float         # fully open throttle [deg]
    bypass_flow_kg_s: float      # idle-air bypass calibration flow m_cal (Eq 3.9) [kg/s]
    bypass_t_cal_k: float        # T0|cal [K]
    bypass_p_cal_pa: float       # p0|cal [Pa]
    pr_linear: float             # pressure ratio above which the flow function is linearised to 0 at pr = 1 [-]

    def validate(self) -> None:
        _check("throttle.cd", self.cd, 0.1, 1.0)
        _check("throttle.bore_m", self.bore_m, 0.01, 0.2, lo_open=True)
        _check("throttle.shaft_m", self.shaft_m, 0.0, self.bore_m * 0.5)
        _check("throttle.theta0_deg", self.theta0_deg, 0.0, 20.0)
        _check("throttle.theta_max_deg", self.theta_max_deg, 45.0, 90.0)
        _check("throttle.bypass_flow_kg_s", self.bypass_flow_kg_s, 0.0, 0.02)
        _check("throttle.bypass_t_cal_k", self.bypass_t_cal_k, 230.0, 330.0)
        _check("throttle.bypass_p_cal_pa", self.bypass_p_cal_pa, 50e3, 120e3)
        _check("throttle.pr_linear", self.pr_linear, 0.9, 0.9999)


@dataclass(frozen=True)
class ManifoldParams:
    v_man_m3: float              # intake manifold + surge tank volume [m^3]
    t_man_k: float               # manifold air temperature [K]
    v_d_m3: float                # engine displacement [m^3]
    n_cyl: int                   # cylinders [-]
    compression_ratio: float     # r [-]
    p_exh_pa: float              # exhaust manifold pressure P_e (Eq 3.20) [Pa]
    delta_t_intake_k: float      # mean intake-air temperature rise during induction (Eqs 3.19-3.20) [K]
    overlap_term_pa: float       # (kappa-1) T_ov m_ov / (kappa T_i V_d) of Eq 3.20 expressed as pressure [Pa]
    ve_peak_speed_rpm: float     # speed of the gas-dynamic (ram/tuning) volumetric-efficiency peak [rpm]
    ve_peak_factor: float        # speed factor phi at the peak [-]
    ve_curv_low_per_krpm2: float   # curvature of phi below the peak [1/krpm^2]
    ve_curv_high_per_krpm2: float  # curvature of phi above the peak [1/krpm^2]
    ve_factor_min: float         # floor of phi at very low / very high speed [-]

    def validate(self) -> None:
        _check("manifold.v_man_m3", self.v_man_m3, 1e-4, 0.05)
        _check("manifold.t_man_k", self.t_man_k, 230.0, 400.0)
        _check("manifold.v_d_m3", self.v_d_m3, 1e-4, 0.01)
        if not isinstance(self.n_cyl, int) or isinstance(self.n_cyl, bool) or not 1 <= self.n_cyl <= 16:
            raise ValueError(f"manifold.n_cyl: must be an integer 1..16, got {self.n_cyl!r}")
        _check("manifold.compression_ratio", self.compression_ratio, 4.0, 20.0)
        _check("manifold.p_exh_pa", self.p_exh_pa, 80e3, 200e3)
        _check("manifold.delta_t_intake_k", self.delta_t_intake_k, 0.0, 80.0)
        _check("manifold.overlap_term_pa", self.overlap_term_pa, 0.0, 20e3)
        _check("manifold.ve_peak_speed_rpm", self.ve_peak_speed_rpm, 1000.0, 7000.0)
        _check("manifold.ve_peak_factor", self.ve_peak_factor, 0.5, 1.5)
        _check("manifold.ve_curv_low_per_krpm2", self.ve_curv_low_per_krpm2, 0.0, 1.0)
        _check("manifold.ve_curv_high_per_krpm2", self.ve_curv_high_per_krpm2, 0.0, 1.0)
        _check("manifold.ve_factor_min", self.ve_factor_min, 0.05, 1.0)


@dataclass(frozen=True)
class FuelParams:
    kappa_film: float            # fraction of injected fuel deposited on the wall (kappa_c, Eq 3.22) [-]
    tau_film_s: float            # film evaporation time constant (tau, Eq 3.23) [s]
    afr_stoich: float            # stoichiometric air/fuel ratio [-]
    fuel_max_kg_s: float         # injector capacity; commands above are clamped [kg/s]

    def validate(self) -> None:
        _check("fuel.kappa_film", self.kappa_film, 0.0, 0.99)
        _check("fuel.tau_film_s", self.tau_film_s, 0.005, 10.0)
        _check("fuel.afr_stoich", self.afr_stoich, 10.0, 20.0)
        _check("fuel.fuel_max_kg_s", self.fuel_max_kg_s, 1e-4, 0.1)


@dataclass(frozen=True)
class TorqueParams:
    """Appendix-F polynomials. Reading: n in krpm, m_ac in g per cylinder per cycle, spark in deg BTDC."""
    ti: tuple[float, float, float, float, float]   # Eq 3.33
    is_: tuple[float, float, float]                # Eq 3.34
    m: tuple[float, float, float, float, float]    # Eq 3.36
    ma: tuple[float, float, float]                 # Eq 3.38
    i: tuple[float, float, float]                  # Eq 3.39
    fp: tuple[float, float, float, float, float]   # Eq 3.40
    lambda_burn_min: float       # rich misfire limit: no indicated torque below [-]
    lambda_burn_max: float       # lean misfire limit: no indicated torque above [-]

    def validate(self) -> None:
        for nm, tup, n in (("ti", self.ti, 5), ("is", self.is_, 3), ("m", self.m, 5), ("ma", self.ma, 3),
                           ("i", self.i, 3), ("fp", self.fp, 5)):
            if len(tup) != n:
                raise ValueError(f"torque.{nm}: needs {n} coefficients, got {len(tup)}")
            for j, v in enumerate(tup):
                _check(f"torque.{nm}{j + 1}", v)
        _check("torque.lambda_burn_min", self.lambda_burn_min, 0.3, 1.0)
        _check("torque.lambda_burn_max", self.lambda_burn_max, 1.0, 3.0)


@dataclass(frozen=True)
class DelayParams:
    intake_to_torque_deg: float    # Delta phi_MBT (Eq 3.47) [deg crank]
    spark_to_torque_deg: float     # Delta phi_SA [deg crank]
    fuel_to_torque_deg: float      # Delta phi_a/f [deg crank]
    friction_delay_deg: float      # Delta phi_f&p [deg crank]
    lambda_intake_deg: float       # Eq 3.49 intake delay [deg crank]
    lambda_combustion_deg: float   # Eq 3.49 combustion delay [deg crank]
    lambda_exhaust_deg: float      # Eq 3.49 exhaust delay [deg crank]
    sensor_tau_s: float            # Eq 3.49 sensor system response (first-order lag) [s]
    delay_min_speed_rpm: float     # below this speed the crank-angle delays are computed at this speed [rpm]

    def validate(self) -> None:
        for f in ("intake_to_torque_deg", "spark_to_torque_deg", "fuel_to_torque_deg", "friction_delay_deg",
                  "lambda_intake_deg", "lambda_combustion_deg", "lambda_exhaust_deg"):
            _check(f"delays.{f}", getattr(self, f), 0.0, 1440.0)
        _check("delays.sensor_tau_s", self.sensor_tau_s, 0.0, 2.0)
        _check("delays.delay_min_speed_rpm", self.delay_min_speed_rpm, 100.0, 1500.0)

    @property
    def lambda_total_deg(self) -> float:
        return self.lambda_intake_deg + self.lambda_combustion_deg + self.lambda_exhaust_deg


@dataclass(frozen=True)
class CrankParams:
    i_eff_kg_m2: float           # effective rotational inertia (Eq 3.43) [kg m^2]
    speed_max_rpm: float         # mechanical ceiling of the integrator (Fig 4.14 limited integrator) [rpm]
    dyno_speed_tau_s: float      # speed-mode dyno speed-loop time constant [s]

    def validate(self) -> None:
        _check("crankshaft.i_eff_kg_m2", self.i_eff_kg_m2, 0.01, 10.0)
        _check("crankshaft.speed_max_rpm", self.speed_max_rpm, 3000.0, 15000.0)
        _check("crankshaft.dyno_speed_tau_s", self.dyno_speed_tau_s, 0.001, 5.0)


@dataclass(frozen=True)
class SensorParams:
    lambda_min: float            # sensor range low [-]
    lambda_max: float            # sensor range high [-]

    def validate(self) -> None:
        _check("sensor.lambda_min", self.lambda_min, 0.3, 1.0)
        _check("sensor.lambda_max", self.lambda_max, 1.0, 5.0)


@dataclass(frozen=True)
class SpecialOpsParams:
    idle_floor_rpm: float        # idle governor target: adds bypass air below this speed [rpm]
    idle_throttle_deg: float     # throttle position whose plate area the IAC feedforward keeps at closed throttle [deg]
    idle_gov_kp_per_rpm: float   # IAC opening per rpm of speed deficit [1/rpm]
    idle_gov_ki_per_rpm_s: float # IAC opening per rpm*s [1/(rpm s)]
    idle_gov_max_flow_kg_s: float  # full IAC valve flow at calibration conditions [kg/s]
    fuel_cut_throttle_deg: float # overrun fuel cut only with the throttle at or below [deg]
    fuel_cut_on_rpm: float       # overrun fuel cut above [rpm]
    fuel_cut_off_rpm: float      # fuel returns below [rpm]
    rev_limit_rpm: float         # rev limiter cuts fuel at [rpm]
    rev_limit_hyst_rpm: float    # fuel returns at rev_limit - hysteresis [rpm]
    stall_rpm: float             # engine stalls below [rpm]
    restart_rpm: float           # a stalled engine fires again above (dyno motoring) [rpm]

    def validate(self) -> None:
        _check("special.idle_floor_rpm", self.idle_floor_rpm, 300.0, 1500.0)
        _check("special.idle_throttle_deg", self.idle_throttle_deg, 0.0, 30.0)
        _check("special.idle_gov_kp_per_rpm", self.idle_gov_kp_per_rpm, 0.0, 1.0)
        _check("special.idle_gov_ki_per_rpm_s", self.idle_gov_ki_per_rpm_s, 0.0, 10.0)
        _check("special.idle_gov_max_flow_kg_s", self.idle_gov_max_flow_kg_s, 0.0, 0.05)
        _check("special.fuel_cut_throttle_deg", self.fuel_cut_throttle_deg, 0.0, 20.0)
        _check("special.fuel_cut_on_rpm", self.fuel_cut_on_rpm, 800.0, 8000.0)
        _check("special.fuel_cut_off_rpm", self.fuel_cut_off_rpm, 500.0, self.fuel_cut_on_rpm)
        _check("special.rev_limit_rpm", self.rev_limit_rpm, 2000.0, 12000.0)
        _check("special.rev_limit_hyst_rpm", self.rev_limit_hyst_rpm, 0.0, 2000.0)
        _check("special.stall_rpm", self.stall_rpm, 50.0, self.idle_floor_rpm)
        _check("special.restart_rpm", self.restart_rpm, self.stall_rpm, 2000.0)


@dataclass(frozen=True)
class EngineParams:
    name: str
    ambient: AmbientParams
    throttle: ThrottleParams
    manifold: ManifoldParams
    fuel: FuelParams
    torque: TorqueParams
    delays: DelayParams
    crankshaft: CrankParams
    sensor: SensorParams
    special: SpecialOpsParams
    dt_s: float                  # default physics step [s]
    load_torque_limit_nm: float  # |load torque| inputs are clamped to this [N m]
    extra_inertia_limit_kg_m2: float  # reflected inertia inputs are clamped to this [kg m^2]

    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if hasattr(v, "validate"):
                v.validate()
        _check("dt_s", self.dt_s, 1e-5, 0.01)
        _check("load_torque_limit_nm", self.load_torque_limit_nm, 10.0, 5000.0)
        _check("extra_inertia_limit_kg_m2", self.extra_inertia_limit_kg_m2, 0.0, 1000.0)
        if self.special.rev_limit_rpm >= self.crankshaft.speed_max_rpm:
            raise ValueError("special.rev_limit_rpm: must be below crankshaft.speed_max_rpm")
        if self.sensor.lambda_min >= self.sensor.lambda_max:
            raise ValueError("sensor.lambda_min: must be below sensor.lambda_max")


_SECTIONS = {
    "ambient": AmbientParams, "throttle": ThrottleParams, "manifold": ManifoldParams, "fuel": FuelParams,
    "torque": TorqueParams, "delays": DelayParams, "crankshaft": CrankParams, "sensor": SensorParams,
    "special": SpecialOpsParams,
}


def _leaf(name: str, node: Any) -> Any:
    if isinstance(node, dict):
        if "value" not in node:
            raise ValueError(f"{name}: YAML entry needs a 'value' key")
        node = node["value"]
    if isinstance(node, list):
        return tuple(float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else x for x in node)
    return node


def params_from_dict(doc: dict) -> EngineParams:
    """Build and validate :class:`EngineParams` from a parsed YAML document."""
    if not isinstance(doc, dict):
        raise ValueError("engine YAML: top level must be a mapping")
    kwargs: dict[str, Any] = {}
    for sec, cls in _SECTIONS.items():
        raw = doc.get(sec)
        if not isinstance(raw, dict):
            raise ValueError(f"{sec}: section missing from engine YAML")
        sk = {}
        for f in fields(cls):
            key = "is" if f.name == "is_" else f.name
            if key not in raw:
                raise ValueError(f"{sec}.{key}: missing from engine YAML")
            val = _leaf(f"{sec}.{key}", raw[key])
            if f.type in ("float",) and isinstance(val, (int, float)) and not isinstance(val, bool):
                val = float(val)
            sk[f.name] = val
        kwargs[sec] = cls(**sk)
    for key in ("dt_s", "load_torque_limit_nm", "extra_inertia_limit_kg_m2"):
        if key not in doc:
            raise ValueError(f"{key}: missing from engine YAML")
        v = _leaf(key, doc[key])
        kwargs[key] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
    p = EngineParams(name=str(_leaf("name", doc.get("name", "engine"))), **kwargs)
    p.validate()
    return p


def load_engine_params(path: str | Path | None = None) -> EngineParams:
    """Load an engine YAML (default: the packaged 4G64 file)."""
    if path is None:
        text = resources.files("engine_plant_node").joinpath("config/4g64.yaml").read_text()
    else:
        text = Path(path).read_text()
    return params_from_dict(yaml.safe_load(text))


def with_changes(params: EngineParams, **section_changes: dict) -> EngineParams:
    """Copy of ``params`` with fields of sections replaced, e.g. ``with_changes(p, fuel={"tau_film_s": 0.2})``."""
    from dataclasses import replace
    kw = {}
    for sec, ch in section_changes.items():
        if isinstance(ch, dict):
            kw[sec] = replace(getattr(params, sec), **ch)
        else:
            kw[sec] = ch
    out = replace(params, **kw)
    out.validate()
    return out


# ---- packed vector for the kernels ---------------------------------------------------------------------------
# Index names are module constants so the kernels read P[P_CD] etc.
_PACK_ORDER = [
    "p_amb", "t_amb", "r_air", "kappa",
    "cd", "bore", "shaft", "theta0", "theta_max", "byp_flow", "byp_t", "byp_p", "pr_lin",
    "v_man", "t_man", "v_d", "n_cyl", "s_m0", "y_m0", "ve_pk_rpm", "ve_pk", "ve_cl", "ve_ch", "ve_min",
    "kappa_f", "tau_f", "afr_s", "fuel_max",
    "ti1", "ti2", "ti3", "ti4", "ti5", "is1", "is2", "is3", "m1", "m2", "m3", "m4", "m5",
    "ma1", "ma2", "ma3", "i1", "i2", "i3", "fp1", "fp2", "fp3", "fp4", "fp5", "lam_burn_min", "lam_burn_max",
    "d_mbt", "d_sa", "d_af", "d_fp", "d_lam", "tau_sens", "d_min_rpm",
    "i_eff", "w_max", "dyno_tau",
    "lam_min", "lam_max",
    "idle_rpm", "idle_thr", "gov_kp", "gov_ki", "gov_flow", "cut_thr", "cut_on", "cut_off", "rev_lim", "rev_hyst",
    "stall_rpm", "restart_rpm",
    "t_lim", "j_lim",
    # derived invariants, filled by engine.packed() (kept out of the per-step kernel)
    "pr_crit", "psi_ch", "idle_area", "iac_area",
]
PIDX = {n: i for i, n in enumerate(_PACK_ORDER)}
N_PARAMS = len(_PACK_ORDER)


def vol_eff_constants(m: ManifoldParams, amb: AmbientParams) -> tuple[float, float]:
    """s_m [-] and y_m [Pa] of Eq 3.16 from the quasi-static cycle analysis (Eqs 3.19-3.20, B.7-B.12).

    With P_ic = P_i, P_io = P_e and constant-pressure induction, B.7 gives
    eta_vol = 1/(1+dT/T_i) * [ (r + (k-1)(r-1)) / (k (r-1)) - P_e / (k (r-1) P_i) ] - overlap,
    hence s_m = (r + (k-1)(r-1)) / (k (r-1) (1+dT/T_i)) and y_m = (P_e/(k (r-1)) + overlap) / (1+dT/T_i).
    """
    r, k = m.compression_ratio, amb.kappa
    heat = 1.0 / (1.0 + m.delta_t_intake_k / m.t_man_k)
    s_m = heat * (r + (k - 1.0) * (r - 1.0)) / (k * (r - 1.0))
    y_m = heat * (m.p_exh_pa / (k * (r - 1.0)) + m.overlap_term_pa)
    return s_m, y_m


def pack(p: EngineParams) -> np.ndarray:
    """Flatten parameters into the float64 vector the numba kernels read (SI units, delays in crank deg)."""
    s_m0, y_m0 = vol_eff_constants(p.manifold, p.ambient)
    t, mf, fu, tq, d, c, sp = p.throttle, p.manifold, p.fuel, p.torque, p.delays, p.crankshaft, p.special
    rpm = 2.0 * math.pi / 60.0
    vals = dict(
        p_amb=p.ambient.p_amb_pa, t_amb=p.ambient.t_amb_k, r_air=p.ambient.r_air_j_kg_k, kappa=p.ambient.kappa,
        cd=t.cd, bore=t.bore_m, shaft=t.shaft_m, theta0=t.theta0_deg, theta_max=t.theta_max_deg,
        byp_flow=t.bypass_flow_kg_s, byp_t=t.bypass_t_cal_k, byp_p=t.bypass_p_cal_pa, pr_lin=t.pr_linear,
        v_man=mf.v_man_m3, t_man=mf.t_man_k, v_d=mf.v_d_m3, n_cyl=float(mf.n_cyl), s_m0=s_m0, y_m0=y_m0,
        ve_pk_rpm=mf.ve_peak_speed_rpm, ve_pk=mf.ve_peak_factor, ve_cl=mf.ve_curv_low_per_krpm2,
        ve_ch=mf.ve_curv_high_per_krpm2, ve_min=mf.ve_factor_min,
        kappa_f=fu.kappa_film, tau_f=fu.tau_film_s, afr_s=fu.afr_stoich, fuel_max=fu.fuel_max_kg_s,
        lam_burn_min=tq.lambda_burn_min, lam_burn_max=tq.lambda_burn_max,
        d_mbt=d.intake_to_torque_deg, d_sa=d.spark_to_torque_deg, d_af=d.fuel_to_torque_deg,
        d_fp=d.friction_delay_deg, d_lam=d.lambda_total_deg, tau_sens=d.sensor_tau_s,
        d_min_rpm=d.delay_min_speed_rpm,
        i_eff=c.i_eff_kg_m2, w_max=c.speed_max_rpm * rpm, dyno_tau=c.dyno_speed_tau_s,
        lam_min=p.sensor.lambda_min, lam_max=p.sensor.lambda_max,
        idle_rpm=sp.idle_floor_rpm, idle_thr=sp.idle_throttle_deg, gov_kp=sp.idle_gov_kp_per_rpm, gov_ki=sp.idle_gov_ki_per_rpm_s,
        gov_flow=sp.idle_gov_max_flow_kg_s, cut_thr=sp.fuel_cut_throttle_deg, cut_on=sp.fuel_cut_on_rpm,
        cut_off=sp.fuel_cut_off_rpm, rev_lim=sp.rev_limit_rpm, rev_hyst=sp.rev_limit_hyst_rpm,
        stall_rpm=sp.stall_rpm, restart_rpm=sp.restart_rpm,
        t_lim=p.load_torque_limit_nm, j_lim=p.extra_inertia_limit_kg_m2,
    )
    for j, v in enumerate(tq.ti):
        vals[f"ti{j + 1}"] = v
    for j, v in enumerate(tq.is_):
        vals[f"is{j + 1}"] = v
    for j, v in enumerate(tq.m):
        vals[f"m{j + 1}"] = v
    for j, v in enumerate(tq.ma):
        vals[f"ma{j + 1}"] = v
    for j, v in enumerate(tq.i):
        vals[f"i{j + 1}"] = v
    for j, v in enumerate(tq.fp):
        vals[f"fp{j + 1}"] = v
    out = np.zeros(N_PARAMS, dtype=np.float64)
    for n, i in PIDX.items():
        if n in vals:
            out[i] = float(vals[n])
    return out
