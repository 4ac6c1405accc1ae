"""Controller gains: declared once in `gains.toml` (unit, range, default), typed here.

`load_gains(path=None, overrides={})` returns a `Gains` from the declaration
file (or a file of the same form, such as one written by `landsite tune
auto`), with per-key overrides `{"controller.position.xy_p": 1.2}`. Unknown
keys, non-numbers, NaN and values outside the declared range raise
`GainsError`, which names the key and the file.
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Mapping

DEFAULT_GAINS_PATH = Path(__file__).with_name("gains.toml")
KEY_PREFIX = "controller."
DECLARATION_FIELDS = ("default", "min", "max", "unit", "doc")


class GainsError(ValueError):
    """A gains file or override is malformed, unknown or out of range."""

    input_error = True


@dataclass(frozen=True)
class PositionGains:
    rate_hz: float
    xy_p: float
    z_p: float
    xy_vel_max_mps: float
    z_vel_max_up_mps: float
    z_vel_max_down_mps: float


@dataclass(frozen=True)
class VelocityGains:
    rate_hz: float
    xy_p: float
    xy_i: float
    xy_d: float
    z_p: float
    z_i: float
    z_d: float
    integral_max_mps2: float
    derivative_cutoff_hz: float
    tilt_max_deg: float
    thrust_max_fraction: float
    thrust_min_fraction: float


@dataclass(frozen=True)
class AttitudeGains:
    rate_hz: float
    roll_p: float
    pitch_p: float
    yaw_p: float
    yaw_weight: float
    roll_rate_max_dps: float
    pitch_rate_max_dps: float
    yaw_rate_max_dps: float


@dataclass(frozen=True)
class RateGains:
    rate_hz: float
    roll_p: float
    roll_i: float
    roll_d: float
    roll_ff: float
    pitch_p: float
    pitch_i: float
    pitch_d: float
    pitch_ff: float
    yaw_p: float
    yaw_i: float
    yaw_d: float
    yaw_ff: float
    integral_max_radps2: float
    derivative_cutoff_hz: float


LOOPS: dict[str, type] = {
    "position": PositionGains,
    "velocity": VelocityGains,
    "attitude": AttitudeGains,
    "rate": RateGains,
}


@dataclass(frozen=True)
class GainSpec:
    key: str  # "controller.<loop>.<gain>"
    default: float
    min: float
    max: float
    unit: str
    doc: str


@dataclass(frozen=True)
class Gains:
    position: PositionGains
    velocity: VelocityGains
    attitude: AttitudeGains
    rate: RateGains

    def flat(self) -> dict[str, float]:
        """All gains as {"controller.<loop>.<gain>": value}."""
        out: dict[str, float] = {}
        for loop in LOOPS:
            group = getattr(self, loop)
            for f in fields(group):
                out[f"{KEY_PREFIX}{loop}.{f.name}"] = getattr(group, f.name)
        return out


def load_specs(path: Path | str | None = None) -> dict[str, GainSpec]:
    """Read and validate a gains declaration file -> {key: GainSpec}, in file order. A file read before and
    unchanged since (same size, inode and modification time) is not parsed again: every mission loads it."""
    path = Path(path) if path is not None else DEFAULT_GAINS_PATH
    try:
        st = path.stat()
    except OSError:
        return _read_specs(path)  # says why it cannot be read
    return dict(_unchanged_specs(str(path), st.st_mtime_ns, st.st_size, st.st_ino))


@functools.lru_cache(maxsize=16)
def _unchanged_specs(path: str, mtime_ns: int, size: int, inode: int) -> dict[str, GainSpec]:
    return _read_specs(Path(path))


def _read_specs(path: Path) -> dict[str, GainSpec]:
    try:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)
    except OSError as exc:
        raise GainsError(f"{path}: cannot read gains file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise GainsError(f"{path}: malformed TOML ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise GainsError(f"{path}: malformed TOML (not UTF-8 text, byte {exc.start})") from None
    specs: dict[str, GainSpec] = {}
    for loop, group in table.items():
        if loop not in LOOPS:
            raise GainsError(f"{path}: unknown loop [{loop}] (known: {', '.join(LOOPS)})")
        known = {f.name for f in fields(LOOPS[loop])}
        for name, decl in group.items():
            key = f"{KEY_PREFIX}{loop}.{name}"
            if name not in known:
                raise GainsError(f"{path}: unknown gain {key}")
            if not isinstance(decl, dict) or set(decl) - set(DECLARATION_FIELDS) or not {"default", "min", "max", "unit"} <= set(decl):
                raise GainsError(f"{path}: {key} must be a table with default, min, max, unit (and doc)")
            lo, hi = _number(decl["min"], f"{key}.min", path), _number(decl["max"], f"{key}.max", path)
            if lo > hi:
                raise GainsError(f"{path}: {key} has min {lo} > max {hi}")
            spec = GainSpec(key, _number(decl["default"], f"{key}.default", path), lo, hi,
                            str(decl["unit"]), str(decl.get("doc", "")))
            _check_range(spec, spec.default, path)
            specs[key] = spec
        missing = known - {k.rsplit(".", 1)[1] for k in specs if k.startswith(f"{KEY_PREFIX}{loop}.")}
        if missing:
            raise GainsError(f"{path}: [{loop}] lacks {', '.join(sorted(missing))}")
    for loop in LOOPS:
        if loop not in table:
            raise GainsError(f"{path}: missing loop [{loop}]")
    return specs


def load_gains(path: Path | str | None = None, overrides: Mapping[str, object] | None = None) -> Gains:
    """Gains from the declaration file with `overrides` applied (keys `controller.<loop>.<gain>`)."""
    source = Path(path) if path is not None else DEFAULT_GAINS_PATH
    specs = load_specs(source)
    values = {key: spec.default for key, spec in specs.items()}
    for key, raw in (overrides or {}).items():
        if key not in specs:
            raise GainsError(f"unknown gain {key} (known gains are listed in {source})")
        value = _number(raw, key, "override")
        _check_range(specs[key], value, "override")
        values[key] = value
    groups = {}
    for loop, cls in LOOPS.items():
        groups[loop] = cls(**{f.name: values[f"{KEY_PREFIX}{loop}.{f.name}"] for f in fields(cls)})
    gains = Gains(**groups)
    _check_consistency(gains, source)
    return gains


def parse_assignments(assignments: list[str] | None) -> dict[str, str]:
    """`["controller.position.xy_p=1.2", ...]` -> {key: "1.2"}; values are validated by `load_gains`."""
    out: dict[str, str] = {}
    for item in assignments or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise GainsError(f"--set expects KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def write_gains(path: Path | str, gains: Gains, specs: Mapping[str, GainSpec] | None = None, header: str = "") -> None:
    """Write a declaration file whose defaults are `gains` (loadable with `load_gains(path)`)."""
    specs = specs or load_specs()
    values = gains.flat()
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    current_loop = None
    for key, spec in specs.items():
        loop, name = key[len(KEY_PREFIX):].split(".")
        if loop != current_loop:
            lines += ["", f"[{loop}]"]
            current_loop = loop
        lines.append(
            f'{name} = {{ default = {values[key]!r}, min = {spec.min!r}, max = {spec.max!r}, '
            f'unit = "{spec.unit}", doc = "{spec.doc}" }}'
        )
    Path(path).write_text("\n".join(lines).lstrip("\n") + "\n")


def _number(raw: object, key: str, source: object) -> float:
    if isinstance(raw, bool):
        raise GainsError(f"{source}: {key} must be a number, got {raw!r}")
    try:
        value = float(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise GainsError(f"{source}: {key} must be a number, got {raw!r}") from None
    except OverflowError:
        raise GainsError(f"{source}: {key} must be finite, got an integer of {len(str(raw))} digits") from None
    if not math.isfinite(value):
        raise GainsError(f"{source}: {key} must be finite, got {raw!r}")
    return value


def _check_range(spec: GainSpec, value: float, source: object) -> None:
    if not spec.min <= value <= spec.max:
        raise GainsError(f"{source}: {spec.key} = {value} is outside [{spec.min}, {spec.max}] {spec.unit}")


def _check_consistency(gains: Gains, source: Path) -> None:
    v = gains.velocity
    if v.thrust_min_fraction >= v.thrust_max_fraction:
        raise GainsError(
            f"{source}: controller.velocity.thrust_min_fraction must be below controller.velocity.thrust_max_fraction"
        )
    rates = [gains.position.rate_hz, gains.velocity.rate_hz, gains.attitude.rate_hz, gains.rate.rate_hz]
    for outer, inner, name in zip(rates, rates[1:], ["velocity", "attitude", "rate"]):
        if inner < outer:
            raise GainsError(f"{source}: controller.{name}.rate_hz = {inner} is slower than the loop around it ({outer} Hz)")
