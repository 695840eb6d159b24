"""Machine parameters: frozen dataclasses in SI units, loaded from a machine file (TOML).

The machine file is the run configuration: engine and ISG map files and ratings, limits, shaft
inertia, the pack (cells in series/parallel, cell tables), the BMS (SoC source, estimator model,
sensor errors) and the controllers' tuning. The shipped file ``nrmm/config/wheel_loader.toml``
(``nrmm machine default`` writes it) reproduces Table 5.1 of the dissertation and documents every
field's unit and source beside its value. The TOML holds units for people (rpm, kW, %); the
dataclasses hold SI (rad/s, W, fractions) and validate themselves in ``__post_init__``; map
files are checked against their schemas (:mod:`nrmm.powertrain.map_files`) when a machine file
is loaded. Every error names the file and the field (``[section] key``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from nrmm.powertrain.bms_parameters import BmsParameters, bms_from_mapping
from nrmm.powertrain.cell_classes import check_cell_classes, resolve_cell_classes
from nrmm.powertrain.machine_sections import section_from_mapping

__all__ = [
    "DEFAULT_MACHINE_FILE",
    "PACK_MODELS",
    "BatteryParameters",
    "ControllerParameters",
    "EngineParameters",
    "GovernorParameters",
    "IsgParameters",
    "PowertrainConfig",
    "ShaftParameters",
    "config_from_mapping",
    "default_config_mapping",
    "default_machine_text",
    "load_powertrain_config",
    "rpm_to_rad_s",
]

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
# the plant's pack: "ecm" the series-resistance EquivalentCircuitPack (controllers and plant share
# its tables), "lmn" the LmnPack of an identified cell LMN (controllers get its extracted tables)
PACK_MODELS = ("ecm", "lmn")
DEFAULT_MACHINE_FILE = "wheel_loader.toml"  # in nrmm/config


def _text(owner: str, **values: object) -> None:
    for name, value in values.items():
        if not isinstance(value, str):
            raise ValueError(f"{owner}.{name}: expected a text (a file reference), got {value!r}")


def rpm_to_rad_s(speed_rpm: float) -> float:
    """Convert a speed in rpm to rad/s."""
    return float(speed_rpm) * RPM_TO_RAD_S


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name}: expected a finite number > 0, got {value!r}")


def _ordered(owner: str, low_name: str, low: float, high_name: str, high: float) -> None:
    if not low < high:
        raise ValueError(
            f"{owner}: expected {low_name} < {high_name}, "
            f"got {low_name}={low!r}, {high_name}={high!r}"
        )


@dataclass(frozen=True)
class ShaftParameters:
    """Shaft of the parallel powertrain (eq. 4.4): inertia and the hybrid speed range."""

    inertia_kg_m2: float = 10.0
    speed_min_rad_s: float = rpm_to_rad_s(1000.0)
    speed_max_rad_s: float = rpm_to_rad_s(2000.0)

    def __post_init__(self) -> None:
        _positive("shaft", inertia_kg_m2=self.inertia_kg_m2, speed_min_rad_s=self.speed_min_rad_s)
        _ordered(
            "shaft",
            "speed_min_rad_s",
            self.speed_min_rad_s,
            "speed_max_rad_s",
            self.speed_max_rad_s,
        )


@dataclass(frozen=True)
class EngineParameters:
    """Diesel engine: rating, power limit, torque lag (eq. 4.5), stall speed, soot factor.

    The source maps are mapped onto the rated engine by similarity scaling: speed by
    :attr:`speed_scale` (rated speeds), power by :attr:`power_scale` (rated powers), torque by
    their quotient :attr:`torque_scale` (see ``nrmm.powertrain.engine``).
    """

    rated_power_W: float = 290e3
    source_rated_power_W: float = 205.7e3
    rated_speed_rad_s: float = rpm_to_rad_s(2000.0)
    source_rated_speed_rad_s: float = rpm_to_rad_s(2180.0)
    max_power_W: float = 215e3
    tau_s: float = 0.1
    stall_speed_rad_s: float = rpm_to_rad_s(600.0)
    low_load_fraction: float = 0.25
    soot_transient_gain: float = 1.0
    soot_gradient_ref_Nm_s: float = 1000.0
    fuel_density_g_l: float = 839.0
    fuel_lhv_J_g: float = 42780.0
    maps_file: str = "nrmm:engine/cat3126e_maps.csv"
    limits_file: str = "nrmm:engine/cat3126e_limits.csv"
    soot_maps_file: str = "nrmm:engine/vw19tdi_maps.csv"
    soot_limits_file: str = "nrmm:engine/vw19tdi_limits.csv"

    def __post_init__(self) -> None:
        _text(
            "engine",
            maps_file=self.maps_file,
            limits_file=self.limits_file,
            soot_maps_file=self.soot_maps_file,
            soot_limits_file=self.soot_limits_file,
        )
        _positive(
            "engine",
            rated_power_W=self.rated_power_W,
            source_rated_power_W=self.source_rated_power_W,
            rated_speed_rad_s=self.rated_speed_rad_s,
            source_rated_speed_rad_s=self.source_rated_speed_rad_s,
            max_power_W=self.max_power_W,
            tau_s=self.tau_s,
            stall_speed_rad_s=self.stall_speed_rad_s,
            soot_gradient_ref_Nm_s=self.soot_gradient_ref_Nm_s,
            fuel_density_g_l=self.fuel_density_g_l,
            fuel_lhv_J_g=self.fuel_lhv_J_g,
        )
        if self.max_power_W > self.rated_power_W:
            raise ValueError(
                f"engine: expected max_power_W <= rated_power_W, got {self.max_power_W!r} > "
                f"{self.rated_power_W!r}"
            )
        if not 0.0 <= self.low_load_fraction < 1.0:
            raise ValueError(
                f"engine.low_load_fraction: expected 0 <= value < 1, got {self.low_load_fraction!r}"
            )
        if not (math.isfinite(self.soot_transient_gain) and self.soot_transient_gain >= 0.0):
            raise ValueError(
                f"engine.soot_transient_gain: expected a finite number >= 0, "
                f"got {self.soot_transient_gain!r}"
            )

    @property
    def power_scale(self) -> float:
        """Power factor of the source maps: rated / source rated power (290/205.7)."""
        return self.rated_power_W / self.source_rated_power_W

    @property
    def speed_scale(self) -> float:
        """Speed factor of the source maps: rated / source rated speed (2000/2180)."""
        return self.rated_speed_rad_s / self.source_rated_speed_rad_s

    @property
    def torque_scale(self) -> float:
        """Torque factor of the source maps: power factor / speed factor (P = T ω)."""
        return self.power_scale / self.speed_scale


@dataclass(frozen=True)
class IsgParameters:
    """ISG + inverter: scaling of the source map, lag (eq. 4.6), lumped thermal model."""

    peak_power_W: float = 120e3
    source_peak_power_W: float = 100e3
    speed_scale: float = 0.5
    reference_voltage_V: float = 630.0
    tau_s: float = 0.05
    thermal_capacity_J_K: float = 40e3
    heat_transfer_W_K: float = 100.0
    coolant_degC: float = 40.0
    initial_degC: float = 40.0
    voltage_min_V: float = 500.0
    voltage_max_V: float = 750.0
    efficiency_file: str = "nrmm:isg/uqm_pm100_eff.csv"
    limits_file: str = "nrmm:isg/uqm_pm100_limits.csv"

    def __post_init__(self) -> None:
        _text("isg", efficiency_file=self.efficiency_file, limits_file=self.limits_file)
        _ordered("isg", "voltage_min_V", self.voltage_min_V, "voltage_max_V", self.voltage_max_V)
        if not self.voltage_min_V <= self.reference_voltage_V <= self.voltage_max_V:
            raise ValueError(
                f"isg.reference_voltage_V: expected a voltage inside the ISG's window "
                f"{self.voltage_min_V!r}..{self.voltage_max_V!r} V, "
                f"got {self.reference_voltage_V!r}"
            )
        _positive(
            "isg",
            peak_power_W=self.peak_power_W,
            source_peak_power_W=self.source_peak_power_W,
            speed_scale=self.speed_scale,
            reference_voltage_V=self.reference_voltage_V,
            tau_s=self.tau_s,
            thermal_capacity_J_K=self.thermal_capacity_J_K,
            heat_transfer_W_K=self.heat_transfer_W_K,
        )

    @property
    def torque_scale(self) -> float:
        """Torque factor: power scale divided by the speed scale (P = T ω)."""
        return self.peak_power_W / self.source_peak_power_W / self.speed_scale


@dataclass(frozen=True)
class BatteryParameters:
    """Pack limits and the 192S2P arrangement of the 4.4 Ah LFP cell (Table 5.1, sec. 3.6)."""

    n_series: int = 192
    n_parallel: int = 2
    cell_capacity_Ah: float = 4.4
    capacity_Ah: float = 8.8
    current_min_A: float = -200.0
    current_max_A: float = 200.0
    voltage_min_V: float = 550.0
    voltage_max_V: float = 700.0
    soc_min: float = 0.2
    soc_max: float = 0.8
    charge_efficiency: float = 0.99
    discharge_efficiency: float = 1.0
    cell_heat_capacity_J_K: float = 833.34
    cell_heat_transfer_W_K: float = 3.686
    initial_soc: float = 0.5
    ambient_degC: float = 25.0
    initial_degC: float = 25.0
    temperature_min_degC: float = 0.0
    temperature_max_degC: float = 40.0
    cell_ocv_file: str = ""
    cell_resistance_file: str = ""
    pack_model: str = "lmn"
    cell_model_file: str = ""
    # None: the pack's default (nrmm.powertrain.cell_classes.SHIPPED_CELL_CLASSES on the LMN pack)
    cell_class_n_series: tuple[float, ...] | None = None
    cell_class_capacity_factors: tuple[float, ...] | None = None
    cell_class_resistance_factors: tuple[float, ...] | None = None
    connection_resistance_ohm: float = 0.04

    def __post_init__(self) -> None:
        resolve_cell_classes(self)
        _text(
            "battery",
            cell_ocv_file=self.cell_ocv_file,
            cell_resistance_file=self.cell_resistance_file,
            pack_model=self.pack_model,
            cell_model_file=self.cell_model_file,
        )
        if self.pack_model not in PACK_MODELS:
            raise ValueError(
                f"battery.pack_model: expected one of {list(PACK_MODELS)}, got {self.pack_model!r}"
            )
        if self.pack_model == "lmn" and (self.cell_ocv_file or self.cell_resistance_file):
            raise ValueError(
                "battery.cell_ocv_file/cell_resistance_file: not used with pack_model = 'lmn' "
                "(the controllers get the tables extracted from battery.cell_model_file); "
                "expected both empty"
            )
        if self.pack_model == "ecm" and self.cell_model_file:
            raise ValueError(
                "battery.cell_model_file: used only with pack_model = 'lmn', got "
                f"{self.cell_model_file!r} with pack_model = 'ecm'"
            )
        self._check_arrangement()

    def with_pack_model(self, pack_model: str) -> BatteryParameters:
        """These parameters with another plant pack and that pack's default cell classes. The
        ECM pack has no cell model file and identical cells; the connection resistance stays
        (the ECM pack folds it into its R table). Cell table files are refused by the LMN pack."""
        if pack_model == self.pack_model:
            return self
        return replace(
            self,
            pack_model=pack_model,
            cell_model_file="" if pack_model == "ecm" else self.cell_model_file,
            cell_class_n_series=None,
            cell_class_capacity_factors=None,
            cell_class_resistance_factors=None,
        )

    def _check_arrangement(self) -> None:
        check_cell_classes(self)
        if not (
            math.isfinite(self.connection_resistance_ohm) and self.connection_resistance_ohm >= 0
        ):
            raise ValueError(
                "battery.connection_resistance_ohm: expected >= 0, got "
                f"{self.connection_resistance_ohm!r}"
            )
        for name in ("n_series", "n_parallel"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"battery.{name}: expected an integer >= 1, got {value!r}")
        _positive(
            "battery",
            cell_capacity_Ah=self.cell_capacity_Ah,
            capacity_Ah=self.capacity_Ah,
            cell_heat_capacity_J_K=self.cell_heat_capacity_J_K,
            cell_heat_transfer_W_K=self.cell_heat_transfer_W_K,
        )
        expected = self.cell_capacity_Ah * self.n_parallel
        if abs(expected - self.capacity_Ah) > 1e-9 * expected:
            raise ValueError(
                f"battery.capacity_Ah: expected n_parallel x cell_capacity_Ah = {expected!r}, "
                f"got {self.capacity_Ah!r}"
            )
        _ordered(
            "battery", "current_min_A", self.current_min_A, "current_max_A", self.current_max_A
        )
        _ordered(
            "battery", "voltage_min_V", self.voltage_min_V, "voltage_max_V", self.voltage_max_V
        )
        _ordered("battery", "soc_min", self.soc_min, "soc_max", self.soc_max)
        _ordered(
            "battery",
            "temperature_min_degC",
            self.temperature_min_degC,
            "temperature_max_degC",
            self.temperature_max_degC,
        )
        for name in ("soc_min", "soc_max", "initial_soc"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"battery.{name}: expected a fraction in 0..1, got {value!r}")
        for name in ("charge_efficiency", "discharge_efficiency"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"battery.{name}: expected 0 < value <= 1, got {value!r}")


@dataclass(frozen=True)
class GovernorParameters:
    """ECU speed governor of the conventional machine (PI with back-calculation anti-windup)."""

    idle_speed_rad_s: float = rpm_to_rad_s(800.0)
    max_speed_rad_s: float = rpm_to_rad_s(2100.0)
    kp_Nm_s_rad: float = 60.0
    ki_Nm_rad: float = 90.0
    anti_windup_gain: float = 1.0

    def __post_init__(self) -> None:
        _positive(
            "governor",
            idle_speed_rad_s=self.idle_speed_rad_s,
            kp_Nm_s_rad=self.kp_Nm_s_rad,
            ki_Nm_rad=self.ki_Nm_rad,
        )
        _ordered(
            "governor",
            "idle_speed_rad_s",
            self.idle_speed_rad_s,
            "max_speed_rad_s",
            self.max_speed_rad_s,
        )
        if not (math.isfinite(self.anti_windup_gain) and self.anti_windup_gain >= 0.0):
            raise ValueError(
                f"governor.anti_windup_gain: expected a finite number >= 0, "
                f"got {self.anti_windup_gain!r}"
            )

    def speed_demand_rad_s(self, accelerator: float) -> float:
        """Speed demand proportional to the accelerator angle α in 0..1 (section 5.2.3)."""
        return self.idle_speed_rad_s + accelerator * (self.max_speed_rad_s - self.idle_speed_rad_s)


# the ICE torque-rate rule of the MPCs: "testbed" 500 N·m/s, 1500 N·m/s after 15 samples at the
# limit (section 5.2.3); "constant" torque_gradient_max_Nm_s (section 5.2.2's simulations)
PHLEGMATISATION_RULES = ("testbed", "constant")


@dataclass(frozen=True)
class ControllerParameters:
    """MPC tuning of Table 5.1 for the hybrid energy manager, and the ECMS baseline's tuning.

    ``phlegmatisation`` selects the ICE torque-rate limit of the slave and the master (one of
    :data:`PHLEGMATISATION_RULES`): ``"testbed"`` (the default) is section 5.2.3's 500 N·m/s,
    relaxed to 1500 N·m/s after 15 samples at the limit; ``"constant"`` is section 5.2.2's
    simulations, a constant ``torque_gradient_max_Nm_s`` (1000 N·m/s in the shipped file).
    ``slave_move_weight_divisor`` divides the slave's R_s and R̃_s against Q_s
    (:class:`nrmm.control.mpc.slave.SlaveMpcParameters`).
    """

    dt_master_s: float = 0.25
    horizon_master: int = 100
    q_master: tuple[float, ...] = (0.1, 10.0)
    r_master: float = 0.01
    horizon_slave: int = 25
    q_slave: float = 100.0
    r_slave: tuple[float, float] = (10.0, 2.0)
    r_tilde_slave: tuple[float, float] = (0.5, 1.0)
    slave_move_weight_divisor: float = 1.0
    torque_gradient_max_Nm_s: float = 1000.0
    phlegmatisation: str = "testbed"
    ecms_s0: float = 2.3
    ecms_kp: float = 20.0
    master_cost: str = "economic"
    master_charge_value_g: float = 1175.0
    master_terminal_weight_g: float = 5.0
    master_soc_weight_g: float = 0.03

    def __post_init__(self) -> None:
        _positive(
            "controller",
            ecms_s0=self.ecms_s0,
            dt_master_s=self.dt_master_s,
            r_master=self.r_master,
            q_slave=self.q_slave,
            slave_move_weight_divisor=self.slave_move_weight_divisor,
            torque_gradient_max_Nm_s=self.torque_gradient_max_Nm_s,
        )
        if self.phlegmatisation not in PHLEGMATISATION_RULES:
            raise ValueError(
                f"controller.phlegmatisation: expected one of {list(PHLEGMATISATION_RULES)}, "
                f"got {self.phlegmatisation!r}"
            )
        if self.master_cost not in ("tracking", "economic"):
            raise ValueError(
                "controller.master_cost: expected 'tracking' or 'economic', "
                f"got {self.master_cost!r}"
            )
        for name in ("master_charge_value_g", "master_terminal_weight_g", "master_soc_weight_g"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"controller.{name}: expected a finite number >= 0, got {value!r}")
        for name in ("horizon_master", "horizon_slave"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"controller.{name}: expected an integer >= 1, got {value!r}")
        for name in ("r_slave", "r_tilde_slave"):
            value = getattr(self, name)
            if len(value) != 2 or min(value) <= 0:
                raise ValueError(f"controller.{name}: expected two positive numbers, got {value!r}")


@dataclass(frozen=True)
class PowertrainConfig:
    """All powertrain parameters; :func:`load_powertrain_config` builds it from TOML."""

    dt_s: float = 0.01
    shaft: ShaftParameters = ShaftParameters()
    engine: EngineParameters = EngineParameters()
    isg: IsgParameters = IsgParameters()
    battery: BatteryParameters = BatteryParameters()
    governor: GovernorParameters = GovernorParameters()
    controller: ControllerParameters = ControllerParameters()
    bms: BmsParameters = field(default_factory=BmsParameters)

    def __post_init__(self) -> None:
        _positive("simulation", dt_s=self.dt_s)
        isg, pack = self.isg, self.battery
        if isg.voltage_min_V > pack.voltage_min_V or isg.voltage_max_V < pack.voltage_max_V:
            raise ValueError(
                f"isg.voltage_min_V/voltage_max_V: the ISG's DC window {isg.voltage_min_V!r}.."
                f"{isg.voltage_max_V!r} V does not cover the pack's window "
                f"{pack.voltage_min_V!r}..{pack.voltage_max_V!r} V (battery.voltage_min_V/"
                "voltage_max_V); expected the inverter to run at every pack voltage"
            )


def load_powertrain_config(path: str | Path | None = None) -> PowertrainConfig:
    """Load and validate a powertrain TOML file (default: the shipped Table 5.1 file).

    Parameters
    ----------
    path : str or Path, optional
        A TOML file with the sections of ``nrmm/config/wheel_loader.toml``; missing sections and
        keys take the defaults.

    Returns
    -------
    PowertrainConfig
        For a file, its map files are read and checked too
        (:func:`nrmm.powertrain.map_files.check_map_files`); an error names the file and field.
    """
    if path is None:
        return config_from_mapping(default_config_mapping(), f"nrmm/config/{DEFAULT_MACHINE_FILE}")
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{source}: cannot read the machine file ({exc})") from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML ({exc})") from exc
    config = config_from_mapping(raw, source, base_dir=Path(path).resolve().parent)
    from nrmm.powertrain.map_files import check_map_files

    try:
        check_map_files(config)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    return config


def default_machine_text() -> str:
    """The shipped machine file (the wheel loader of Table 5.1) as text, with its comments."""
    resource = resources.files("nrmm") / "config" / DEFAULT_MACHINE_FILE
    return resource.read_text(encoding="utf-8")


def default_config_mapping() -> dict[str, Any]:
    """The shipped configuration as the TOML's nested mapping (sections -> keys -> values)."""
    return tomllib.loads(default_machine_text())


def config_from_mapping(
    raw: dict[str, Any], source: str = "configuration", base_dir: Path | None = None
) -> PowertrainConfig:
    """Validate a TOML-shaped mapping (the units of the TOML file) into a PowertrainConfig.

    ``source`` names the mapping in error messages (a file name, or a study's run);
    ``base_dir`` is the folder that relative map-file paths start from (default: the working
    folder).
    """
    try:
        return _config_from_mapping(raw, source, base_dir)
    except ValueError as err:
        text = str(err)
        raise ValueError(text if text.startswith(source) else f"{source}: {text}") from None


def _config_from_mapping(
    raw: dict[str, Any], source: str, base_dir: Path | None
) -> PowertrainConfig:
    sections = {
        "shaft": ShaftParameters,
        "engine": EngineParameters,
        "isg": IsgParameters,
        "battery": BatteryParameters,
        "governor": GovernorParameters,
        "controller": ControllerParameters,
    }
    unknown = set(raw) - set(sections) - {"simulation", "bms"}
    if unknown:
        raise ValueError(
            f"{source}: unknown sections {sorted(unknown)}; "
            f"expected {sorted([*sections, 'simulation', 'bms'])}"
        )
    kwargs: dict[str, Any] = {
        name: section_from_mapping(cls, name, raw.get(name, {}), base_dir)
        for name, cls in sections.items()
    }
    bms = bms_from_mapping(raw.get("bms", {}))
    if bms.model_file:
        from dataclasses import replace

        from nrmm.powertrain.map_files import resolve_reference

        bms = replace(bms, model_file=resolve_reference(bms.model_file, base_dir))
    kwargs["bms"] = bms
    simulation = raw.get("simulation", {})
    if set(simulation) - {"dt_s"}:
        raise ValueError(f"{source}: [simulation] expects only dt_s, got {sorted(simulation)}")
    if "dt_s" in simulation:
        kwargs["dt_s"] = float(simulation["dt_s"])
    return PowertrainConfig(**kwargs)
