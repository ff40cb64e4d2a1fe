"""Engine parameters: frozen dataclasses loaded from ``{value, unit, source}`` YAML (config/4g64.yaml).

Loading, key paths and type checks are :mod:`afr_hil_common.params`; each section checks its own ranges in
``__post_init__`` (messages name the field, the loader puts the section in front: ``throttle.cd: ...``) and
:class:`EngineParams` the checks across sections. A field's ``unit`` metadata is the unit its YAML leaf must
state. The kernels read the packed vector of :func:`pack` (:mod:`.packing`).
"""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from afr_hil_common.params import check_range, coerce, load, read_yaml

from .packing import N_PARAMS, N_TC_MAX, PIDX, pack, vol_eff_constants  # noqa: F401 - public API of this module


def _unit(unit: str, **more) -> Any:
    """A field whose YAML leaf must state ``unit``."""
    return field(metadata={"unit": unit, **more})


@dataclass(frozen=True)
class AmbientParams:
    p_amb_pa: float = _unit("Pa")              # ambient (throttle upstream stagnation) pressure [Pa]
    t_amb_k: float = _unit("K")                # ambient temperature [K]
    r_air_j_kg_k: float = _unit("J/(kg K)")    # gas constant of air [J/(kg K)]
    kappa: float = _unit("-")                  # ratio of specific heats [-]

    def __post_init__(self) -> None:
        check_range("p_amb_pa", self.p_amb_pa, 50e3, 120e3)
        check_range("t_amb_k", self.t_amb_k, 230.0, 330.0)
        check_range("r_air_j_kg_k", self.r_air_j_kg_k, 280.0, 295.0)
        check_range("kappa", self.kappa, 1.2, 1.45)


@dataclass(frozen=True)
class ThrottleParams:
    cd: float = _unit("-")                     # discharge coefficient of the full-open plate (Eqs 3.4-3.5) [-]
    bore_m: float = _unit("m")                 # throttle bore diameter D (Eq 3.3) [m]
    shaft_m: float = _unit("m")                # throttle shaft diameter d (Eq 3.3) [m]
    theta0_deg: float = _unit("deg")           # plate angle at closed position (minimum leakage) [deg]
    theta_max_deg: float = _unit("deg")        # fully open throttle [deg]
    tc_knots_deg: tuple[float, ...] = _unit("deg")   # knot angles of TC(theta) (Eq 3.6), first = idle, last = max
    tc_values: tuple[float, ...] = _unit("-")        # TC at the knots: C_d1 A / (C_d1 A)(theta_max) (Eq 3.6) [-]
    bypass_flow_kg_s: float = _unit("kg/s")    # idle-air bypass calibration flow m_cal (Eq 3.9) [kg/s]
    bypass_t_cal_k: float = _unit("K")         # T0|cal (Eq 3.9) [K]
    bypass_p_cal_pa: float = _unit("Pa")       # p0|cal (Eq 3.9) [Pa]
    pr_linear: float = _unit("-")              # pressure ratio above which the flow function is linearised [-]

    def __post_init__(self) -> None:
        check_range("cd", self.cd, 0.1, 1.0)
        check_range("bore_m", self.bore_m, 0.01, 0.2, lo_open=True)
        check_range("shaft_m", self.shaft_m, 0.0, self.bore_m * 0.5)
        check_range("theta0_deg", self.theta0_deg, 0.0, 20.0)
        check_range("theta_max_deg", self.theta_max_deg, 45.0, 90.0)
        self._check_tc()
        check_range("bypass_flow_kg_s", self.bypass_flow_kg_s, 0.0, 0.02)
        check_range("bypass_t_cal_k", self.bypass_t_cal_k, 230.0, 330.0)
        check_range("bypass_p_cal_pa", self.bypass_p_cal_pa, 50e3, 120e3)
        check_range("pr_linear", self.pr_linear, 0.9, 0.9999)

    def _check_tc(self) -> None:
        """TC knots (Eq 3.6): 2..N_TC_MAX, angles strictly increasing inside (0, theta_max] and ending at
        theta_max, values in (0, 1], non-decreasing (effective area grows with opening) and TC(theta_max) = 1."""
        xs, ys = self.tc_knots_deg, self.tc_values
        if not 2 <= len(xs) <= N_TC_MAX:
            raise ValueError(f"tc_knots_deg: needs 2..{N_TC_MAX} knots, got {len(xs)}")
        if len(ys) != len(xs):
            raise ValueError(f"tc_values: needs one value per knot ({len(xs)}), got {len(ys)}")
        for j, (x, y) in enumerate(zip(xs, ys)):
            check_range(f"tc_knots_deg[{j}]", x, 0.0, self.theta_max_deg, lo_open=True)
            check_range(f"tc_values[{j}]", y, 0.0, 1.0, lo_open=True)
        if any(b <= a for a, b in zip(xs, xs[1:])):
            raise ValueError(f"tc_knots_deg: must be strictly increasing, got {list(xs)}")
        if any(b < a for a, b in zip(ys, ys[1:])):
            raise ValueError(f"tc_values: must be non-decreasing (effective area grows with opening), got {list(ys)}")
        if xs[-1] != self.theta_max_deg:
            raise ValueError(f"tc_knots_deg: last knot must be theta_max_deg ({self.theta_max_deg}), got {xs[-1]}")
        if ys[-1] != 1.0:
            raise ValueError(f"tc_values: TC(theta_max) must be 1 (Eq 3.6), got {ys[-1]}")


@dataclass(frozen=True)
class ManifoldParams:
    v_man_m3: float = _unit("m^3")             # intake manifold + surge tank volume (Eq 3.12) [m^3]
    t_man_k: float = _unit("K")                # manifold air temperature [K]
    v_d_m3: float = _unit("m^3")               # engine displacement [m^3]
    n_cyl: int = _unit("-")                    # cylinders [-]
    compression_ratio: float = _unit("-")      # r (Eq 3.20) [-]
    p_exh_pa: float = _unit("Pa")              # exhaust manifold pressure P_e (Eq 3.20) [Pa]
    delta_t_intake_k: float = _unit("K")       # mean intake-air temperature rise during induction (Eq 3.19) [K]
    overlap_term_pa: float = _unit("Pa")       # (kappa-1) T_ov m_ov / (kappa T_i V_d) of Eq 3.20 as pressure [Pa]
    ve_peak_speed_rpm: float = _unit("rpm")    # speed of the gas-dynamic volumetric-efficiency peak [rpm]
    ve_peak_factor: float = _unit("-")         # speed factor phi at the peak [-]
    ve_curv_low_per_krpm2: float = _unit("1/krpm^2")    # curvature of phi below the peak [1/krpm^2]
    ve_curv_high_per_krpm2: float = _unit("1/krpm^2")   # curvature of phi above the peak [1/krpm^2]
    ve_factor_min: float = _unit("-")          # floor of phi at very low / very high speed [-]

    def __post_init__(self) -> None:
        check_range("v_man_m3", self.v_man_m3, 1e-4, 0.05)
        check_range("t_man_k", self.t_man_k, 230.0, 400.0)
        check_range("v_d_m3", self.v_d_m3, 1e-4, 0.01)
        if isinstance(self.n_cyl, bool) or not isinstance(self.n_cyl, int):
            raise ValueError(f"n_cyl: must be an integer, got {self.n_cyl!r}")
        check_range("n_cyl", self.n_cyl, 1, 16)
        check_range("compression_ratio", self.compression_ratio, 4.0, 20.0)
        check_range("p_exh_pa", self.p_exh_pa, 80e3, 200e3)
        check_range("delta_t_intake_k", self.delta_t_intake_k, 0.0, 80.0)
        check_range("overlap_term_pa", self.overlap_term_pa, 0.0, 20e3)
        check_range("ve_peak_speed_rpm", self.ve_peak_speed_rpm, 1000.0, 7000.0)
        check_range("ve_peak_factor", self.ve_peak_factor, 0.5, 1.5)
        check_range("ve_curv_low_per_krpm2", self.ve_curv_low_per_krpm2, 0.0, 1.0)
        check_range("ve_curv_high_per_krpm2", self.ve_curv_high_per_krpm2, 0.0, 1.0)
        check_range("ve_factor_min", self.ve_factor_min, 0.05, 1.0)


@dataclass(frozen=True)
class FuelParams:
    kappa_film: float = _unit("-")             # fraction of injected fuel deposited on the wall (Eq 3.22) [-]
    tau_film_s: float = _unit("s")             # film evaporation time constant (Eq 3.23) [s]
    afr_stoich: float = _unit("-")             # stoichiometric air/fuel ratio [-]
    fuel_max_kg_s: float = _unit("kg/s")       # injector capacity; commands above are clamped [kg/s]

    def __post_init__(self) -> None:
        check_range("kappa_film", self.kappa_film, 0.0, 0.99)
        check_range("tau_film_s", self.tau_film_s, 0.005, 10.0)
        check_range("afr_stoich", self.afr_stoich, 10.0, 20.0)
        check_range("fuel_max_kg_s", self.fuel_max_kg_s, 1e-4, 0.1)


@dataclass(frozen=True)
class TorqueParams:
    """Appendix-F polynomials. Reading: n in krpm, m_ac in g per cylinder per cycle, spark in deg BTDC.

    The coefficients' units are mixed (the YAML says how to read each); only their count and finiteness are
    checked (by the type: a fixed-length tuple of floats)."""
    ti: tuple[float, float, float, float, float]   # Eq 3.33
    is_: tuple[float, float, float] = field(metadata={"key": "is"})   # Eq 3.34
    m: tuple[float, float, float, float, float]    # Eq 3.36
    ma: tuple[float, float, float]                 # Eq 3.38
    i: tuple[float, float, float]                  # Eq 3.39
    fp: tuple[float, float, float, float, float]   # Eq 3.40
    lambda_burn_min: float = _unit("-")            # rich misfire limit: no indicated torque below [-]
    lambda_burn_max: float = _unit("-")            # lean misfire limit: no indicated torque above [-]

    def __post_init__(self) -> None:
        check_range("lambda_burn_min", self.lambda_burn_min, 0.3, 1.0)
        check_range("lambda_burn_max", self.lambda_burn_max, 1.0, 3.0)


_CRANK_DELAYS = ("intake_to_torque_deg", "spark_to_torque_deg", "fuel_to_torque_deg", "friction_delay_deg",
                 "lambda_intake_deg", "lambda_combustion_deg", "lambda_exhaust_deg")


@dataclass(frozen=True)
class DelayParams:
    intake_to_torque_deg: float = _unit("deg crank")    # Delta phi_MBT (Eq 3.47) [deg crank]
    spark_to_torque_deg: float = _unit("deg crank")     # Delta phi_SA (Eq 3.47) [deg crank]
    fuel_to_torque_deg: float = _unit("deg crank")      # Delta phi_a/f (Eq 3.47) [deg crank]
    friction_delay_deg: float = _unit("deg crank")      # Delta phi_f&p (Eq 3.47) [deg crank]
    lambda_intake_deg: float = _unit("deg crank")       # Eq 3.49 intake delay [deg crank]
    lambda_combustion_deg: float = _unit("deg crank")   # Eq 3.49 combustion delay [deg crank]
    lambda_exhaust_deg: float = _unit("deg crank")      # Eq 3.49 exhaust delay [deg crank]
    sensor_tau_s: float = _unit("s")           # Eq 3.49 sensor system response (first-order lag) [s]
    delay_min_speed_rpm: float = _unit("rpm")  # below this speed the crank-angle delays use this speed [rpm]

    def __post_init__(self) -> None:
        for name in _CRANK_DELAYS:
            check_range(name, getattr(self, name), 0.0, 1440.0)
        check_range("sensor_tau_s", self.sensor_tau_s, 0.0, 2.0)
        check_range("delay_min_speed_rpm", self.delay_min_speed_rpm, 100.0, 1500.0)

    @property
    def lambda_total_deg(self) -> float:
        """Intake + combustion + exhaust transport delay of Eq 3.49 [deg crank]."""
        return self.lambda_intake_deg + self.lambda_combustion_deg + self.lambda_exhaust_deg


@dataclass(frozen=True)
class CrankParams:
    i_eff_kg_m2: float = _unit("kg m^2")       # effective rotational inertia (Eq 3.43) [kg m^2]
    speed_max_rpm: float = _unit("rpm")        # mechanical ceiling of the integrator (Fig 4.14) [rpm]
    dyno_speed_tau_s: float = _unit("s")       # speed-mode dyno speed-loop time constant [s]

    def __post_init__(self) -> None:
        check_range("i_eff_kg_m2", self.i_eff_kg_m2, 0.01, 10.0)
        check_range("speed_max_rpm", self.speed_max_rpm, 3000.0, 15000.0)
        check_range("dyno_speed_tau_s", self.dyno_speed_tau_s, 0.001, 5.0)


@dataclass(frozen=True)
class SensorParams:
    lambda_min: float = _unit("-")             # sensor range low [-]
    lambda_max: float = _unit("-")             # sensor range high [-]

    def __post_init__(self) -> None:
        check_range("lambda_min", self.lambda_min, 0.3, 1.0)
        check_range("lambda_max", self.lambda_max, 1.0, 5.0)
        if self.lambda_min >= self.lambda_max:
            raise ValueError(f"lambda_min: must be below lambda_max ({self.lambda_max})")


@dataclass(frozen=True)
class SpecialOpsParams:
    """Engine-side special operation (special_ops.py). Overrun fuel cut and rev limiter are the ECU's
    (afr_controller_node ``ecu_functions``); the plant keeps stall, misfire and a hard protection cut."""

    idle_governor_enabled: bool = _unit("-")   # idle-air valve (governor + dashpot); off for a real ECU
    idle_floor_rpm: float = _unit("rpm")       # idle governor target: adds bypass air below this speed [rpm]
    idle_throttle_deg: float = _unit("deg")    # plate angle whose area the IAC feedforward keeps when closed [deg]
    idle_gov_kp_per_rpm: float = _unit("1/rpm")          # IAC opening per rpm of speed deficit [1/rpm]
    idle_gov_ki_per_rpm_s: float = _unit("1/(rpm s)")    # IAC opening per rpm*s [1/(rpm s)]
    idle_gov_max_flow_kg_s: float = _unit("kg/s")        # full IAC valve flow at calibration conditions [kg/s]
    protection_rpm: float = _unit("rpm")       # engine-protection overspeed cut at [rpm] (flag FLAG_REV_LIMIT)
    protection_hyst_rpm: float = _unit("rpm")  # fuel returns at protection_rpm - hysteresis [rpm]
    stall_rpm: float = _unit("rpm")            # engine stalls below [rpm]
    restart_rpm: float = _unit("rpm")          # a stalled engine fires again above (dyno motoring) [rpm]

    def __post_init__(self) -> None:
        check_range("idle_floor_rpm", self.idle_floor_rpm, 300.0, 1500.0)
        check_range("idle_throttle_deg", self.idle_throttle_deg, 0.0, 30.0)
        check_range("idle_gov_kp_per_rpm", self.idle_gov_kp_per_rpm, 0.0, 1.0)
        check_range("idle_gov_ki_per_rpm_s", self.idle_gov_ki_per_rpm_s, 0.0, 10.0)
        check_range("idle_gov_max_flow_kg_s", self.idle_gov_max_flow_kg_s, 0.0, 0.05)
        check_range("protection_rpm", self.protection_rpm, 2000.0, 12000.0)
        check_range("protection_hyst_rpm", self.protection_hyst_rpm, 0.0, 2000.0)
        check_range("stall_rpm", self.stall_rpm, 50.0, self.idle_floor_rpm)
        check_range("restart_rpm", self.restart_rpm, self.stall_rpm, 2000.0)


@dataclass(frozen=True)
class EngineParams:
    name: str = _unit("-")
    ambient: AmbientParams
    throttle: ThrottleParams
    manifold: ManifoldParams
    fuel: FuelParams
    torque: TorqueParams
    delays: DelayParams
    crankshaft: CrankParams
    sensor: SensorParams
    special: SpecialOpsParams
    dt_s: float = _unit("s")                   # default physics step [s]
    load_torque_limit_nm: float = _unit("N m")            # |load torque| inputs are clamped to this [N m]
    extra_inertia_limit_kg_m2: float = _unit("kg m^2")    # reflected inertia inputs are clamped to this [kg m^2]

    def __post_init__(self) -> None:
        check_range("dt_s", self.dt_s, 1e-5, 0.01)
        check_range("load_torque_limit_nm", self.load_torque_limit_nm, 10.0, 5000.0)
        check_range("extra_inertia_limit_kg_m2", self.extra_inertia_limit_kg_m2, 0.0, 1000.0)
        # the protection cut must act below the integrator's ceiling, or it never cuts
        if self.special.protection_rpm >= self.crankshaft.speed_max_rpm:
            raise ValueError(f"special.protection_rpm: must be below crankshaft.speed_max_rpm "
                             f"({self.crankshaft.speed_max_rpm} rpm), got {self.special.protection_rpm}")


def params_from_dict(doc: Any) -> EngineParams:
    """Build and validate :class:`EngineParams` from a parsed engine YAML document (ValueError names the key)."""
    return load(EngineParams, doc)


def load_engine_params(path: str | Path | None = None) -> EngineParams:
    """Load an engine YAML file (default: the packaged 4G64, ``engine_plant_node/config/4g64.yaml``)."""
    if path is None:
        return params_from_dict(read_yaml(package="engine_plant_node", resource="config/4g64.yaml"))
    return params_from_dict(read_yaml(path))


def with_changes(params: EngineParams, **changes: Any) -> EngineParams:
    """Copy of ``params`` with fields replaced, e.g. ``with_changes(p, fuel={"tau_film_s": 0.2}, dt_s=2e-3)``.

    A section takes a mapping of field changes (or a whole section object); the new values pass the same type
    and range checks as the YAML, and errors name the dotted path (``fuel.tau_film_s: ...``)."""
    kw = {name: _changed(name, params, ch) for name, ch in changes.items()}
    return dataclasses.replace(params, **kw)


def _changed(path: str, parent: Any, change: Any) -> Any:
    """The new value of field ``path.rsplit('.')[-1]`` of ``parent``, type- and range-checked."""
    name = path.rsplit(".", 1)[-1]
    hints = typing.get_type_hints(type(parent))
    if name not in hints:
        raise ValueError(f"{path}: unknown parameter")
    old = getattr(parent, name)
    if not (dataclasses.is_dataclass(old) and isinstance(change, Mapping)):
        return change if dataclasses.is_dataclass(change) else coerce(path, change, hints[name])
    kw = {n: _changed(f"{path}.{n}", old, v) for n, v in change.items()}
    try:
        return dataclasses.replace(old, **kw)
    except ValueError as exc:     # the section names the field; put its path in front as the loader does
        raise ValueError(f"{path}.{exc}") from None
