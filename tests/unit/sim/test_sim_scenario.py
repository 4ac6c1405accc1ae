import pytest

from sim.world.scenario import ScenarioError, load_scenario, parse_scenario, parse_set_options

SCENARIO_TOML = """
name = "blocked_first"
seed = 7
[world]
size_m = [120, 100]
terrain = "hills"
relief_m = 3.0
[base]
xy = [-45, -40]
[goal]
xy = [35, 30]
[planner]
memory_slots = 1
cost_model = "time"
[[sites]]
name = "a"
xy = [25, 30]
p_good = 0.6
sense_cost = 20.0
land_cost = 40.0
truth = "blocked"
obstacle = "parked_quadrotor"
[[sites]]
name = "b"
xy = [40, 10]
p_good = 0.5
sense_cost = 20.0
land_cost = 40.0
truth = "slope"
slope_deg = 20.0
[wind]
mean_mps = [2.0, -1.0]
gust_mps = 0.5
[mission]
cruise_speed_mps = 8.0
[expect]
outcome = "landed"
landed_site = "b"
visited = ["a", "b"]
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_loads_every_section(tmp_path):
    sc = load_scenario(write(tmp_path, SCENARIO_TOML))
    assert sc.name == "blocked_first" and sc.seed == 7
    assert sc.world.size_m == (120.0, 100.0) and sc.world.terrain == "hills"
    assert sc.planner.memory_slots == 1 and sc.planner.cost_model == "time"
    assert [s.name for s in sc.sites] == ["a", "b"]
    assert sc.sites[0].obstacle == "parked_quadrotor" and sc.sites[1].slope_deg == 20.0
    assert sc.wind.mean_mps == (2.0, -1.0) and sc.wind.gust_mps == 0.5
    assert sc.mission.cruise_speed_mps == 8.0
    assert sc.expect.visited == ("a", "b") and sc.expect.landed_site == "b"


def test_scenario_is_frozen(raw):
    sc = parse_scenario(raw)
    with pytest.raises(AttributeError):
        sc.seed = 4


@pytest.mark.parametrize("mutate, key", [
    (lambda r: r.update(colour="red"), "colour"),
    (lambda r: r["world"].update(size=[1, 2]), "world.size"),
    (lambda r: r["sites"][1].update(prob=0.3), "sites[1].prob"),
    (lambda r: r["planner"].update(memory_slots="one"), "planner.memory_slots"),
    (lambda r: r["sites"][0].update(p_good=1.2), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(p_good=-0.1), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(p_good=float("nan")), "sites[0].p_good"),
    (lambda r: r["sites"][0].update(xy=[70, 0]), "sites[0].xy"),
    (lambda r: r["sites"][0].update(xy=[0, 0, 0]), "sites[0].xy"),
    (lambda r: r["base"].update(xy=[-61, 0]), "base.xy"),
    (lambda r: r["sites"][0].update(truth="muddy"), "sites[0].truth"),
    (lambda r: r["sites"][0].update(truth="blocked"), "sites[0].obstacle"),
    (lambda r: r["sites"][0].update(truth="blocked", obstacle="tree"), "sites[0].obstacle"),
    (lambda r: r["sites"][0].update(slope_deg=10.0), "sites[0].slope_deg"),
    (lambda r: r["sites"][0].update(truth="rough"), "sites[0].rubble_m"),
    (lambda r: r["sites"][1].update(name="site1"), "sites[1].name"),
    (lambda r: r["sites"][1].update(xy=[27, 31]), "sites[1].xy"),
    (lambda r: r["world"].update(terrain="heightmap"), "world.heightmap"),
    (lambda r: r.update(mission={"cruise_speed_mps": 0.0}), "mission.cruise_speed_mps"),
    (lambda r: r.update(expect={"outcome": "landed", "landed_site": "nowhere"}), "expect.landed_site"),
    (lambda r: r.update(expect={"outcome": "flew_away"}), "expect.outcome"),
    (lambda r: r.update(wind={"mean_mps": [1.0]}), "wind.mean_mps"),
    (lambda r: r.pop("base"), "base"),
])
def test_bad_input_names_file_and_key(raw, mutate, key):
    mutate(raw)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(raw, source="some/file.toml")
    assert err.value.input_error is True
    assert str(err.value).startswith(f"some/file.toml: {key}"), str(err.value)


WALL = {"name": "wall", "shape": "box", "xy": [0, 0], "size_m": [40, 0.4, 10], "yaw_deg": 30}
TREE = {"name": "tree", "shape": "cylinder", "xy": [10, -20], "radius_m": 0.4, "height_m": 9}


def test_structures_and_ceiling(raw):
    raw["structures"] = [WALL, TREE, {"shape": "box", "xy": [-20, 10], "size_m": [5, 5, 3]}]
    raw["world"]["ceiling_m"] = 12.0
    raw["mission"] = {"clearance_m": 0.8}
    sc = parse_scenario(raw)
    wall, tree, unnamed = sc.structures
    assert wall.size_m == (40.0, 0.4, 10.0) and wall.yaw_deg == 30.0 and wall.radius_m is None
    assert tree.radius_m == 0.4 and tree.height_m == 9.0 and tree.size_m is None
    assert unnamed.name == "structure2"
    assert sc.world.ceiling_m == 12.0 and sc.mission.clearance_m == 0.8
    assert parse_scenario({k: v for k, v in raw.items() if k != "structures"}).structures == ()


@pytest.mark.parametrize("structure, message", [
    ({**WALL, "xy": [25, 27]}, r"structures\[0\]: structure 'wall' covers the landing area of site 'site1'"),
    ({**TREE, "xy": [-44, -43]}, r"structures\[0\]: structure 'tree' covers the landing area of base"),
    ({**WALL, "xy": [50, 0]}, r"structures\[0\]: structure 'wall' reaches off the map"),
    ({**WALL, "radius_m": 1.0}, r"structures\[0\].radius_m: only for shape = 'cylinder'"),
    ({**TREE, "yaw_deg": 10.0}, r"structures\[0\].yaw_deg: only for shape = 'box'"),
    ({"shape": "box", "xy": [0, 0]}, r"structures\[0\].size_m: required when shape = 'box'"),
    ({**WALL, "size_m": [40, 0.4]}, r"structures\[0\].size_m: expected 3 numbers"),
    ({**WALL, "size_m": [40, 0.4, -1]}, r"structures\[0\].size_m"),
    ({**TREE, "shape": "cone"}, r"structures\[0\].shape: 'cone' is not one of box, cylinder"),
    ({**TREE, "colour": "green"}, r"structures\[0\].colour: unknown key"),
])
def test_bad_structures_name_file_key_and_what_they_hit(raw, structure, message):
    raw["structures"] = [structure]
    with pytest.raises(ScenarioError, match=f"^some/file.toml: {message}"):
        parse_scenario(raw, source="some/file.toml")


def test_duplicate_structure_names(raw):
    raw["structures"] = [TREE, {**TREE, "xy": [-10, 20]}]
    with pytest.raises(ScenarioError, match=r"structures\[1\].name: duplicate structure name 'tree'"):
        parse_scenario(raw, source="f.toml")


def test_sites_may_be_as_close_as_their_landing_areas(raw):
    raw["sites"][1]["xy"] = [31, 30]  # 6 m from site1: the two 3 m landing areas touch
    assert parse_scenario(raw).sites[1].xy == (31.0, 30.0)
    raw["sites"][1]["xy"] = [30.9, 30]
    with pytest.raises(ScenarioError, match=r"sites\[1\].xy: site 'site2' is 5.9 m from 'site1'"):
        parse_scenario(raw)


def test_bad_toml_names_file(tmp_path):
    path = write(tmp_path, "name = \n")
    with pytest.raises(ScenarioError, match=str(path)):
        load_scenario(path)


def test_unreadable_files_name_the_file(raw, tmp_path):
    with pytest.raises(ScenarioError, match=f"{tmp_path}: cannot read scenario file"):
        load_scenario(tmp_path)  # a folder
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe name = 1")
    with pytest.raises(ScenarioError, match=f"{binary}: not UTF-8"):
        load_scenario(binary)
    (tmp_path / "map.npy").write_text("not a numpy file")
    raw["world"].update(terrain="heightmap", heightmap="map.npy")
    # Read with the scenario, before any world is built or output folder made.
    with pytest.raises(ScenarioError, match="s.toml: world.heightmap: .*map.npy: cannot read"):
        parse_scenario(raw, source="s.toml", base_dir=tmp_path)


def test_set_overrides_apply_before_validation(tmp_path):
    path = write(tmp_path, SCENARIO_TOML)
    sc = load_scenario(path, overrides=parse_set_options(
        ["planner.memory_slots=0", "sites.b.slope_deg=25.0", "mission.cruise_height_m=12.5"]), seed=11)
    assert sc.planner.memory_slots == 0 and sc.sites[1].slope_deg == 25.0
    assert sc.mission.cruise_height_m == 12.5 and sc.seed == 11
    with pytest.raises(ScenarioError, match="no site named 'zz'"):
        load_scenario(path, overrides={"sites.zz.p_good": "0.3"})
    with pytest.raises(ScenarioError, match="mission.cruise_height_m"):
        load_scenario(path, overrides={"mission.cruise_height_m": "'high'"})
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_set_options(["memory_slots"])
    with pytest.raises(ScenarioError, match="--set base.xy.x: base.xy is not a table"):
        load_scenario(path, overrides={"base.xy.x": "1"})


def test_controller_lidar_estimator_overrides(raw):
    raw["controller"] = {"position": {"xy_p": 1.2}, "velocity.xy_i": 0.5}
    raw["lidar"] = {"max_range_m": 20.0, "range_noise_m": 0.02}
    raw["assess"] = {"max_slope_deg": 12.0}
    raw["estimator"] = {"position_sigma_m": 0.02}
    sc = parse_scenario(raw, source="f.toml")
    assert dict(sc.controller_overrides) == {"controller.position.xy_p": 1.2, "controller.velocity.xy_i": 0.5}
    assert dict(sc.lidar_overrides) == {"max_range_m": 20.0, "range_noise_m": 0.02}
    assert dict(sc.assess_overrides) == {"max_slope_deg": 12.0}
    assert dict(sc.estimator_noise) == {"position_sigma_m": 0.02}


@pytest.mark.parametrize("section, table, key", [
    ("controller", {"position": {"xy_gain": 1.0}}, "xy_gain"),
    ("controller", {"position": {"xy_p": 99.0}}, "xy_p"),
    ("lidar", {"beam_count": 100}, "beam_count"),
    ("lidar", {"max_range_m": -1.0}, "max_range_m"),
    ("assess", {"max_slope_deg": "steep"}, "max_slope_deg"),
    ("estimator", {"position_noise": 0.1}, "position_noise"),
    ("estimator", {"position_sigma_m": -0.1}, "position_sigma_m"),
])
def test_bad_overrides_name_file_and_key(raw, section, table, key):
    raw[section] = table
    with pytest.raises(ValueError) as err:
        parse_scenario(raw, source="some/file.toml")
    assert getattr(err.value, "input_error", False)
    assert "some/file.toml" in str(err.value) and key in str(err.value)


def test_every_scenario_key_is_documented():
    import dataclasses
    from pathlib import Path

    from sim.world import scenario as s

    doc = (Path(__file__).resolve().parents[3] / "docs" / "scenarios.md").read_text()
    keys = {"name", "description", "seed", "base.xy", "goal.xy"}
    for cls in (s.WorldConfig, s.PlannerConfig, s.SiteConfig, s.StructureConfig, s.WindConfig, s.MissionConfig,
                s.ExpectConfig):
        keys |= {f.name for f in dataclasses.fields(cls)}
    from sim.faults.kinds import KINDS, PARAMETERS

    keys |= {"kind", "start_s", "end_s", *KINDS, *(p.name for ps in PARAMETERS.values() for p in ps)}
    sections = ["[world]", "[base]", "[planner]", "[[sites]]", "[[structures]]", "[wind]", "[mission]", "[controller]", "[lidar]",
                "[assess]", "[estimator]", "[[faults]]", "[expect]"]
    missing = [k for k in sorted(keys) if f"`{k}`" not in doc] + [t for t in sections if f"### `{t}`" not in doc]
    assert not missing, missing
