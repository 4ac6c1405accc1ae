"""The compiled least signed distance to a structure equals `Structure.signed_distance_m`'s minimum to the bit."""
import numpy as np

from sim.inflight.approach import least_signed_distance_m, structure_params
from sim.world.geometry import Structure


def test_equals_numpy_to_the_bit():
    rng = np.random.default_rng(7)
    for k in range(600):
        st = Structure("s", "cylinder" if k % 3 == 0 else "box", tuple(rng.uniform(-50, 50, 2)),
                       tuple(rng.uniform(0.2, 70, 2)), float(rng.uniform(-4, 4)), float(rng.uniform(-2, 3)),
                       float(rng.uniform(3, 40)))
        pts = rng.uniform(-120, 120, (int(rng.integers(1, 60)), 3))
        pts[:, 2] = rng.uniform(-5, 50, len(pts))
        if k % 4 == 0:  # about the footprint, inside included
            pts[:, :2] = np.array(st.center_xy_m) + rng.uniform(-1.1, 1.1, (len(pts), 2)) * np.array(st.half_xy_m)
        assert least_signed_distance_m(pts, structure_params(st)) == float(st.signed_distance_m(pts).min())


def test_no_points_is_inf():
    st = Structure("s", "box", (0.0, 0.0), (1.0, 2.0), 0.0, 0.0, 3.0)
    assert least_signed_distance_m(np.zeros((0, 3)), structure_params(st)) == np.inf
