import dataclasses

import pytest

from perception import AssessConfig, ElevationMap, LidarConfig, PerceptionError, assess_site
from perception.config import config_from_mapping


@pytest.mark.parametrize("key, value", [
    ("max_range_m", -1.0), ("min_range_m", -0.1), ("beams", 0), ("beams", 1), ("fov_deg", 0.0),
    ("scan_period_s", 0.0), ("range_noise_m", float("nan")), ("dropout_prob", 1.5), ("mode", "diagonal"),
    ("max_incidence_deg", 95.0), ("seed", -3),
])
def test_bad_lidar_config_names_the_key(key, value):
    with pytest.raises(PerceptionError, match=key) as info:
        LidarConfig(**{key: value})
    assert info.value.input_error is True
    assert isinstance(info.value, ValueError)


def test_max_range_must_exceed_min_range():
    with pytest.raises(PerceptionError, match="max_range_m"):
        LidarConfig(min_range_m=5.0, max_range_m=2.0)


def test_default_lidar_is_the_hokuyo_utm30lx():
    cfg = LidarConfig()
    assert cfg.beams == 1081 and cfg.resolution_deg == pytest.approx(0.25)
    assert cfg.beam_offsets_s()[-1] == pytest.approx(0.025 * 270 / 360)


@pytest.mark.parametrize("key, value", [
    ("max_slope_deg", 0.0), ("max_foot_step_m", -0.01), ("min_coverage", 1.5), ("shift_radius_m", -0.1),
    ("min_points_per_cell", 0), ("plane_radius_factor", 0.5), ("ransac_hypotheses", 0), ("peak_spread_k", -0.1),
    ("refine_step_m", -0.01), ("refine_step_m", 0.06), ("refine_step_m", 0.001), ("refine_candidates", 0),
])
def test_bad_assess_config_names_the_key(key, value):
    with pytest.raises(PerceptionError, match=key):
        AssessConfig(**{key: value})


def test_bad_footprint_names_the_key(footprint):
    with pytest.raises(PerceptionError, match="footprint.feet_radius_m"):
        dataclasses.replace(footprint, feet_radius_m=0.0)
    with pytest.raises(PerceptionError, match="footprint.rotor_radius_m"):
        dataclasses.replace(footprint, rotor_radius_m=0.5 * footprint.feet_radius_m)


def test_footprint_larger_than_the_map_is_an_error(footprint):
    small = ElevationMap((0.0, 0.0), half_size_m=0.4)
    with pytest.raises(PerceptionError, match="footprint") as info:
        assess_site(small, (0.0, 0.0), footprint)
    assert "half_size_m" in str(info.value)
    big = ElevationMap((0.0, 0.0), half_size_m=1.5)
    with pytest.raises(PerceptionError, match="footprint"):
        assess_site(big, (1.2, 0.0), footprint)  # the nominal point is too close to the map edge


def test_bad_map_config_names_the_key():
    with pytest.raises(PerceptionError, match="cell_m"):
        ElevationMap((0, 0), cell_m=0.0)
    with pytest.raises(PerceptionError, match="half_size_m"):
        ElevationMap((0, 0), half_size_m=-1.0)


def test_config_from_mapping_rejects_unknown_keys_and_names_the_source():
    assert config_from_mapping(LidarConfig, {"range_noise_m": 0.02}, "s.toml [lidar]").range_noise_m == 0.02
    with pytest.raises(PerceptionError, match=r"s.toml \[lidar\]: max_rang: unknown key"):
        config_from_mapping(LidarConfig, {"max_rang": 3.0}, "s.toml [lidar]")
    with pytest.raises(PerceptionError, match=r"s.toml \[lidar\]: beams"):
        config_from_mapping(LidarConfig, {"beams": 0}, "s.toml [lidar]")


def test_cli_bad_input_exits_2(capsys):
    from sim.cli.main import main

    assert main(["bench", "perception", "--cases", "0"]) == 2
    assert "--cases" in capsys.readouterr().err
