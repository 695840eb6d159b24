"""A study file (TOML): machines, cycles, strategies and parameters -> the list of runs.

.. code-block:: toml

    [study]
    strategies = ["hybrid-rule", "ecms"]
    repetitions = 1                  # cycle repetitions per run
    soc_value_g = 1175.0             # g of fuel per unit SoC for the SoC-corrected fuel
    machines = ["loader.toml"]       # machine files (relative to the study file); default:
                                     # the shipped wheel loader

    [[cycle]]
    reference = "reference-1"        # or: type = "v", duration_s = 60, seeds = [1, 2]
                                     # or: file = "my_cycle.parquet" (relative to the study file)

    [grid]                           # every combination
    "controller.q_master" = [1.0, 10.0]
    "strategy.ecms.s0" = [2.4, 2.6]

    [random]                         # n draws, uniform in [low, high], combined with the grid
    n = 4
    seed = 0
    "battery.n_parallel" = { low = 1, high = 3, integer = true }

    [[point]]                        # explicit parameter sets, combined with the grid
    "isg.speed_scale" = 0.5

A parameter is addressed by its path: ``section.key`` of the machine file (the shipped one is
``nrmm/config/wheel_loader.toml``; in that file's units), applied to every machine of the study,
or ``strategy.NAME.PARAM``, a
:func:`nrmm.control.make_strategy` parameter that applies to the runs of strategy ``NAME`` only.
Everything is checked here, before any run starts; an error names the file and the path.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CycleSpec",
    "MachineSpec",
    "RunSpec",
    "StudySpec",
    "load_study",
    "machine_mapping",
    "parse_study",
]

CYCLE_TYPES = ("y", "v", "load-carry")
DEFAULT_SOC_VALUE_G = 1175.0  # the DP's marginal value of charge on the reference cycles


@dataclass(frozen=True)
class CycleSpec:
    """One duty cycle of a study: a reference cycle, a generated one, or a file."""

    kind: str  # "reference", "generated" or "file"
    name: str  # reference-N, the cycle type, or the file's path
    duration_s: float | None = None
    seed: int | None = None
    digest: str | None = None  # a file's content hash: a changed file is a new configuration

    @property
    def label(self) -> str:
        if self.kind == "generated":
            return f"{self.name}:{self.duration_s:g}s:seed{self.seed}"
        return Path(self.name).name if self.kind == "file" else self.name

    @property
    def duration_s_known(self) -> float | None:
        """The cycle's length without loading it (None for a file)."""
        if self.kind == "generated":
            return self.duration_s
        if self.kind == "reference":
            from nrmm.cycles.reference import REFERENCE_CYCLES

            return REFERENCE_CYCLES[int(self.name.removeprefix("reference-"))].duration_s
        return None

    def load(self) -> Any:
        """The duty-cycle table."""
        from nrmm.cycles import generate_cycle, read_duty_cycle, reference_cycle

        if self.kind == "reference":
            return reference_cycle(self.name)
        if self.kind == "generated":
            assert self.duration_s is not None
            return generate_cycle(self.name, self.duration_s, seed=self.seed)
        return read_duty_cycle(self.name)


@dataclass(frozen=True)
class MachineSpec:
    """The machine of a run: a machine file, or the shipped wheel loader (``path`` None)."""

    path: str | None = None
    digest: str | None = None  # the file's content hash: an edited file is a new configuration

    @property
    def label(self) -> str:
        return Path(self.path).name if self.path else "wheel loader (shipped)"

    @property
    def base_dir(self) -> Path | None:
        """The folder its map files are relative to."""
        return Path(self.path).parent if self.path else None

    def mapping(self) -> dict[str, Any]:
        """The machine file as its TOML mapping."""
        from nrmm.powertrain.parameters import default_config_mapping

        if self.path is None:
            return default_config_mapping()
        return tomllib.loads(Path(self.path).read_text(encoding="utf-8"))


SHIPPED_MACHINE = MachineSpec()


@dataclass(frozen=True)
class RunSpec:
    """One run: a machine, a cycle, a strategy and the parameter values (by path)."""

    cycle: CycleSpec
    strategy: str
    parameters: dict[str, Any]
    repetitions: int
    soc_value_g: float
    machine: MachineSpec = SHIPPED_MACHINE

    @property
    def machine_overrides(self) -> dict[str, dict[str, Any]]:
        """The ``section.key`` parameters as a nested TOML-shaped mapping."""
        out: dict[str, dict[str, Any]] = {}
        for path, value in self.parameters.items():
            if not path.startswith("strategy."):
                section, key = path.split(".", 1)
                out.setdefault(section, {})[key] = value
        return out

    @property
    def strategy_parameters(self) -> dict[str, Any]:
        """The ``strategy.NAME.PARAM`` parameters of this run's strategy."""
        prefix = f"strategy.{self.strategy}."
        return {
            p.removeprefix(prefix): v for p, v in self.parameters.items() if p.startswith(prefix)
        }

    @property
    def run_id(self) -> str:
        """Hash of the full configuration: the same run in a rerun is skipped by it."""
        key = {
            "cycle": [self.cycle.kind, self.cycle.name, self.cycle.duration_s, self.cycle.seed,
                      self.cycle.digest],
            "strategy": self.strategy,
            "parameters": self.parameters,
            "repetitions": self.repetitions,
        }  # fmt: skip
        if self.machine.path is not None:  # the shipped machine keeps the ids it always had
            key["machine"] = [self.machine.path, self.machine.digest]
        text = json.dumps(key, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StudySpec:
    """A parsed, checked study."""

    source: str
    strategies: tuple[str, ...]
    cycles: tuple[CycleSpec, ...]
    parameter_sets: tuple[dict[str, Any], ...]
    repetitions: int = 1
    soc_value_g: float = DEFAULT_SOC_VALUE_G
    parameter_paths: tuple[str, ...] = field(default=())
    machines: tuple[MachineSpec, ...] = (SHIPPED_MACHINE,)

    def runs(self) -> list[RunSpec]:
        """Every run: machines x cycles x strategies x parameter sets (strategy parameters of
        other strategies dropped, so a strategy that ignores a parameter runs once per value
        set)."""
        out: dict[str, RunSpec] = {}
        for machine, cycle, strategy, params in itertools.product(
            self.machines, self.cycles, self.strategies, self.parameter_sets
        ):
            own = {
                p: v
                for p, v in params.items()
                if not p.startswith("strategy.") or p.startswith(f"strategy.{strategy}.")
            }
            run = RunSpec(cycle, strategy, own, self.repetitions, self.soc_value_g, machine)
            out.setdefault(run.run_id, run)
        return list(out.values())


def load_study(path: str | Path) -> StudySpec:
    """Read and check a study file; ValueError names the file and the offending entry."""
    source = str(path)
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{source}: cannot read the study ({exc.strerror or exc})") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{source}: not a valid TOML file ({exc})") from exc
    return parse_study(raw, source, base=Path(path).resolve().parent)


def parse_study(raw: dict[str, Any], source: str, base: Path | None = None) -> StudySpec:
    """Check a study mapping (the TOML's content); see the module docstring for its layout."""
    from nrmm.control.registry import STRATEGY_NAMES

    unknown = sorted(set(raw) - {"study", "cycle", "grid", "random", "point"})
    if unknown:
        raise ValueError(
            f"{source}: unknown table(s) {unknown}; expected study, cycle, grid, random, point"
        )
    study = _table(raw.get("study", {}), source, "study")
    strategies = study.get("strategies")
    if not isinstance(strategies, list) or not strategies:
        raise ValueError(f"{source}: study.strategies: expected a non-empty list of names")
    for name in strategies:
        if name not in STRATEGY_NAMES:
            raise ValueError(
                f"{source}: study.strategies: unknown strategy {name!r}; "
                f"expected one of {list(STRATEGY_NAMES)}"
            )
    repetitions = study.get("repetitions", 1)
    if not isinstance(repetitions, int) or isinstance(repetitions, bool) or repetitions < 1:
        raise ValueError(f"{source}: study.repetitions: expected an integer >= 1")
    soc_value = study.get("soc_value_g", DEFAULT_SOC_VALUE_G)
    if not isinstance(soc_value, int | float) or not math.isfinite(soc_value) or soc_value < 0:
        raise ValueError(f"{source}: study.soc_value_g: expected a finite number >= 0")
    extra = sorted(set(study) - {"strategies", "repetitions", "soc_value_g", "name", "machines"})
    if extra:
        raise ValueError(f"{source}: study: unknown key(s) {extra}")
    machines = _machines(study.get("machines"), source, base or Path.cwd())
    cycles = _cycles(raw.get("cycle"), source, base or Path.cwd())
    sets = _parameter_sets(raw, source)
    paths = sorted({p for s in sets for p in s})
    for p in paths:
        _check_path(p, tuple(strategies), source)
    spec = StudySpec(
        source=source,
        strategies=tuple(strategies),
        cycles=tuple(cycles),
        parameter_sets=tuple(sets),
        repetitions=repetitions,
        soc_value_g=float(soc_value),
        parameter_paths=tuple(paths),
        machines=tuple(machines),
    )
    for run in spec.runs():
        _check_machine(run, source)
    return spec


# -- pieces ----------------------------------------------------------------------------------
def _table(value: Any, source: str, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{source}: {name}: expected a table")
    return value


def _machines(value: Any, source: str, base: Path) -> list[MachineSpec]:
    """``study.machines``: machine files, each read and checked (maps included) here."""
    from nrmm.powertrain import load_powertrain_config

    if value is None:
        return [SHIPPED_MACHINE]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{source}: study.machines: expected a non-empty list of file names")
    out = []
    for name in value:
        path = (base / name).resolve()
        if not path.is_file():
            raise ValueError(f"{source}: study.machines: {name}: no such file")
        try:
            load_powertrain_config(path)
        except ValueError as exc:
            raise ValueError(f"{source}: study.machines: {exc}") from None
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        out.append(MachineSpec(str(path), digest))
    if len({m.path for m in out}) < len(out):
        raise ValueError(f"{source}: study.machines: a file is listed twice")
    return out


def _cycles(value: Any, source: str, base: Path) -> list[CycleSpec]:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{source}: expected at least one [[cycle]] table")
    out: list[CycleSpec] = []
    for n, entry in enumerate(value, start=1):
        where = f"{source}: cycle {n}"
        entry = _table(entry, source, f"cycle {n}")
        kinds = [k for k in ("reference", "type", "file") if k in entry]
        if len(kinds) != 1:
            raise ValueError(f"{where}: expected exactly one of reference, type, file")
        if "reference" in entry:
            ref = entry["reference"]
            if ref not in {f"reference-{k}" for k in range(1, 5)}:
                raise ValueError(f"{where}: reference: expected reference-1 .. reference-4")
            out.append(CycleSpec("reference", ref))
        elif "file" in entry:
            path = (base / str(entry["file"])).resolve()
            try:
                digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
            except OSError as exc:
                raise ValueError(f"{where}: file {path}: cannot read it ({exc.strerror})") from exc
            out.append(CycleSpec("file", str(path), digest=digest))
        else:
            out.extend(_generated(entry, where))
    return out


def _generated(entry: dict[str, Any], where: str) -> list[CycleSpec]:
    kind = entry["type"]
    if kind not in CYCLE_TYPES:
        raise ValueError(f"{where}: type: expected one of {list(CYCLE_TYPES)}, got {kind!r}")
    duration = entry.get("duration_s")
    if not isinstance(duration, int | float) or not 1.0 <= duration <= 86_400.0:
        raise ValueError(f"{where}: duration_s: expected seconds in [1, 86400]")
    seeds = entry.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ValueError(f"{where}: seeds: expected a non-empty list of integers")
    return [CycleSpec("generated", kind, float(duration), int(s)) for s in seeds]


def _parameter_sets(raw: dict[str, Any], source: str) -> list[dict[str, Any]]:
    grid = _table(raw.get("grid", {}), source, "grid")
    for path, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{source}: grid.{path}: expected a non-empty list of values")
    sets: list[dict[str, Any]] = [
        dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())
    ]
    points = raw.get("point")
    if points is not None:
        if not isinstance(points, list) or not points:
            raise ValueError(f"{source}: point: expected [[point]] tables")
        sets = [{**s, **_table(p, source, "point")} for s in sets for p in points]
    if "random" in raw:
        draws = _random_draws(_table(raw["random"], source, "random"), source)
        sets = [{**s, **d} for s in sets for d in draws]
    return sets


def _random_draws(spec: dict[str, Any], source: str) -> list[dict[str, Any]]:
    n, seed = spec.get("n"), spec.get("seed", 0)
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"{source}: random.n: expected an integer >= 1")
    rng = np.random.default_rng(seed)
    ranges = {k: v for k, v in spec.items() if k not in ("n", "seed")}
    if not ranges:
        raise ValueError(f"{source}: random: expected at least one parameter range")
    draws: list[dict[str, Any]] = [{} for _ in range(n)]
    for path, r in ranges.items():
        r = _table(r, source, f"random.{path}")
        low, high = r.get("low"), r.get("high")
        if not (isinstance(low, int | float) and isinstance(high, int | float) and low <= high):
            raise ValueError(f"{source}: random.{path}: expected low <= high, both numbers")
        if r.get("integer", False):
            values: list[Any] = [int(v) for v in rng.integers(int(low), int(high) + 1, n)]
        else:
            values = [float(v) for v in rng.uniform(low, high, n)]
        for d, v in zip(draws, values, strict=True):
            d[path] = v
    return draws


def _check_path(path: str, strategies: tuple[str, ...], source: str) -> None:
    from nrmm.control.registry import strategy_parameters
    from nrmm.powertrain.parameters import default_config_mapping

    parts = path.split(".")
    if parts[0] == "strategy":
        if len(parts) != 3:
            raise ValueError(f"{source}: {path}: expected strategy.NAME.PARAM")
        name, param = parts[1], parts[2]
        if name not in strategies:
            raise ValueError(
                f"{source}: {path}: strategy {name!r} is not in study.strategies {list(strategies)}"
            )
        valid = list(strategy_parameters(name))
        if param not in valid:
            raise ValueError(f"{source}: {path}: unknown parameter; {name} takes {valid}")
        return
    sections = default_config_mapping()
    if len(parts) != 2 or parts[0] not in sections:
        raise ValueError(
            f"{source}: {path}: unknown parameter path; expected SECTION.KEY with SECTION one of "
            f"{sorted(sections)}, or strategy.NAME.PARAM"
        )


def machine_mapping(run: RunSpec) -> dict[str, Any]:
    """The run's machine file as a mapping, with the run's overrides.

    Sizing by ``battery.n_parallel`` (or ``battery.cell_capacity_Ah``) keeps the pack
    consistent: unless given too, ``capacity_Ah`` becomes ``n_parallel x cell_capacity_Ah``
    and the current limits scale with the number of parallel strings.
    """
    from nrmm.powertrain.parameters import default_config_mapping

    raw = run.machine.mapping()
    base = {**default_config_mapping()["battery"], **raw.get("battery", {})}  # its own pack
    raw["battery"] = dict(base)
    for section, values in run.machine_overrides.items():
        raw.setdefault(section, {}).update(values)
    battery, given = raw["battery"], run.machine_overrides.get("battery", {})
    if {"n_parallel", "cell_capacity_Ah"} & set(given):
        if "capacity_Ah" not in given:
            battery["capacity_Ah"] = battery["n_parallel"] * battery["cell_capacity_Ah"]
        ratio = battery["n_parallel"] / base["n_parallel"]
        for key in ("current_min_A", "current_max_A"):
            if key not in given and isinstance(battery["n_parallel"], int):
                battery[key] = base[key] * ratio
    return raw


def _check_machine(run: RunSpec, source: str) -> None:
    """Build the run's powertrain configuration: wrong keys, types and ranges fail here."""
    from nrmm.powertrain.parameters import config_from_mapping

    label = ", ".join(f"{k} = {v!r}" for k, v in run.parameters.items()) or "defaults"
    try:
        config_from_mapping(
            machine_mapping(run), f"{source} ({label})", base_dir=run.machine.base_dir
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc)) from exc
