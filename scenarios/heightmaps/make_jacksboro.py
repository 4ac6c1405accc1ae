"""Make `jacksboro.npy`: a 3.6 km x 3.6 km window of the USGS DEM sample that
matplotlib ships (`jacksboro_fault_dem.npz`, 3 arc-second cells, about 74 m
east-west by 93 m north-south at its latitude), for `scenarios/jacksboro.toml`.

The window straddles the Jacksboro fault: a long straight ridge between the
dissected ridges and valleys to the north-west and the flat valley floor to the
south-east. The scenario stretches it over 300 m and scales its relief to 15 m.
The 39 x 48 DEM cells are resampled (cubic) to a square 121 x 121 grid, 2.5 m
at map scale: bilinear interpolation of the raw cells would crease the terrain
along the 7.7 m cell edges. Row 0 is the north edge, as the scenario expects.

    .venv/bin/python scenarios/heightmaps/make_jacksboro.py   # rewrites jacksboro.npy beside this file
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

WINDOW_M = 3600.0
ROW0, COL0 = 100, 250          # the window's north-west DEM cell
GRID = 121


def jacksboro_window() -> np.ndarray:
    import matplotlib.cbook as cbook
    from scipy.ndimage import map_coordinates

    dem = cbook.get_sample_data("jacksboro_fault_dem.npz")
    z = dem["elevation"].astype(float)
    lat = np.radians(0.5 * (float(dem["ymin"]) + float(dem["ymax"])))
    cell_ns_m = float(dem["dy"]) * 111_320.0
    cell_ew_m = float(dem["dx"]) * 111_320.0 * np.cos(lat)
    rows = ROW0 + np.linspace(0.0, WINDOW_M / cell_ns_m, GRID)
    cols = COL0 + np.linspace(0.0, WINDOW_M / cell_ew_m, GRID)
    R, C = np.meshgrid(rows, cols, indexing="ij")
    grid = map_coordinates(z, [R, C], order=3, mode="nearest")
    return (grid - grid.min()).astype(np.float32)   # metres above the window's lowest point


if __name__ == "__main__":
    out = Path(__file__).with_name("jacksboro.npy")
    grid = jacksboro_window()
    np.save(out, grid)
    print(f"{out}: {grid.shape}, relief {grid.max():.0f} m over {WINDOW_M / 1000:.1f} km")
