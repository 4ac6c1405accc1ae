import math

import pytest

from controller.cascade import Cascade
from controller.gains import (DEFAULT_GAINS_PATH, GainsError, load_gains, load_specs, parse_assignments,
                              write_gains)


def test_every_gain_declared_once_with_unit_range_default():
    specs = load_specs()
    gains = load_gains()
    assert set(specs) == set(gains.flat())
    for key, spec in specs.items():
        assert key.startswith("controller.") and key.count(".") == 2
        assert spec.unit and spec.doc
        assert spec.min <= spec.default <= spec.max
    for key in ("controller.position.xy_p", "controller.position.z_p", "controller.velocity.xy_p",
                "controller.velocity.xy_i", "controller.attitude.roll_p", "controller.rate.roll_p"):
        assert key in specs  # the keys CONTRACTS.md promises


def test_override_applies_and_parses_strings():
    gains = load_gains(overrides=parse_assignments(["controller.position.xy_p=1.25", "controller.rate.yaw_i = 3"]))
    assert gains.position.xy_p == 1.25
    assert gains.rate.yaw_i == 3.0
    assert load_gains().position.xy_p != 1.25


@pytest.mark.parametrize("key, value, match", [
    ("controller.position.xy_q", 1.0, "controller.position.xy_q"),
    ("controller.nope.xy_p", 1.0, "controller.nope.xy_p"),
    ("controller.position.xy_p", 99.0, r"controller.position.xy_p = 99.0 is outside \[0.0, 5.0\]"),
    ("controller.position.xy_p", "nan", "must be finite"),
    ("controller.position.xy_p", 10 ** 400, "must be finite, got an integer of 401 digits"),
    ("controller.position.xy_p", "fast", "must be a number"),
    ("controller.position.xy_p", True, "must be a number"),
])
def test_bad_overrides_name_the_key(key, value, match):
    with pytest.raises(GainsError, match=match) as info:
        load_gains(overrides={key: value})
    assert getattr(info.value, "input_error", False)


def test_bad_assignment_syntax():
    with pytest.raises(GainsError, match="KEY=VALUE"):
        parse_assignments(["controller.position.xy_p"])


def test_malformed_files_name_the_file_and_key(tmp_path):
    bad = tmp_path / "g.toml"
    bad.write_text("[position\n")
    with pytest.raises(GainsError, match="g.toml: malformed TOML"):
        load_gains(bad)
    text = DEFAULT_GAINS_PATH.read_text()
    bad.write_text(text.replace('xy_p = { default = 2.0, min = 0.0, max = 5.0', 'xy_p = { default = 7.0, min = 0.0, max = 5.0', 1))
    with pytest.raises(GainsError, match="g.toml: controller.position.xy_p = 7.0 is outside"):
        load_gains(bad)
    bad.write_text(text.replace("[rate]", "[rate]\nwobble = { default = 1.0, min = 0.0, max = 2.0, unit = \"1\" }"))
    with pytest.raises(GainsError, match="unknown gain controller.rate.wobble"):
        load_gains(bad)
    with pytest.raises(GainsError, match="cannot read"):
        load_gains(tmp_path / "missing.toml")
    bad.write_bytes(b"\xff\xfe[position]")
    with pytest.raises(GainsError, match="g.toml: malformed TOML"):
        load_gains(bad)


def test_written_gains_load_back(tmp_path):
    gains = load_gains(overrides={"controller.velocity.xy_p": 4.5})
    out = tmp_path / "tuned.toml"
    write_gains(out, gains, header="test")
    assert load_gains(out) == gains
    assert load_specs(out)["controller.velocity.xy_p"].unit == "1/s"


def test_loop_rate_must_divide_the_physics_rate(airframe):
    af = airframe
    Cascade(load_gains(), af, 0.002)
    with pytest.raises(GainsError, match="controller.attitude.rate_hz = 300.0"):
        Cascade(load_gains(overrides={"controller.attitude.rate_hz": 300}), af, 0.002)
    with pytest.raises(GainsError, match="slower than the loop around it"):
        load_gains(overrides={"controller.velocity.rate_hz": 25})
    assert math.isclose(Cascade(load_gains(), af, 0.002).divisors.velocity, 5)
