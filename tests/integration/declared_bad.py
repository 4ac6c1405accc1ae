"""A world of two sites whose likelier one is declared bad (tests/integration/test_declared_bad_sites.py,
and the mapping missions that fly one of its draws)."""

TERRAINS = {"flat": 'terrain = "flat"', "hills": 'terrain = "hills"\nrelief_m = 4.0\nhill_wavelength_m = 40.0'}


def declared_bad_scenario(truth: str, key_line: str, terrain: str, seed: int) -> str:
    trees = "" if terrain == "flat" else "".join(
        f'\n[[structures]]\nshape = "cylinder"\nxy = [{15 + dx}, {10 + dy}]\nradius_m = 0.3\nheight_m = 8.0\n'
        for dx, dy in ((4.5, 0.0), (-3.5, 3.5), (0.0, -5.0)))
    return f"""name = "declared_bad"
seed = {seed}

[world]
size_m = [80, 80]
{TERRAINS[terrain]}

[base]
xy = [-25, -25]

[goal]
xy = [20, 25]

[planner]
land2goal_factor = 2.0
return2base_penalty = 300.0

[[sites]]
name = "bad"
xy = [15, 10]
p_good = 0.9
sense_cost = 10.0
land_cost = 20.0
truth = "{truth}"
{key_line}

[[sites]]
name = "clear"
xy = [5, 25]
p_good = 0.5
sense_cost = 10.0
land_cost = 20.0
truth = "clear"
{trees}"""
