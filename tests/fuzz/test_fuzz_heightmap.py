"""Heightmap files (`world.heightmap`, `.npy` or `.png`), fuzzed: arrays of every dtype and shape (NaN,
infinities, spans that overflow, 0-d to 3-d, structured, complex, object), images 8/16-bit and colour, and
either damaged (bytes flipped, cut short) or not a file of that kind at all. The reader is the scenario's
(`sim.world.scenario.read_heightmap`, called by `load_scenario`); an accepted heightmap must give the
world finite terrain. Nothing may reach stderr but the one line: libpng prints to the C stream itself, so
the test watches file descriptor 2. docs/fuzzing.md."""
import io
import os
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fuzzing import byte_garbage, check_input_error, files_in, to_toml
from sim.world.geometry import build_terrain
from sim.world.scenario import load_scenario

SCENARIO = {"name": "hm", "world": {"size_m": [20, 20], "terrain": "heightmap", "relief_m": 4.0,
                                    "resolution_m": 1.0, "pad_radius_m": 1.0, "pad_blend_m": 1.0},
            "base": {"xy": [-6, -6]}, "goal": {"xy": [6, 6]},
            "sites": [{"name": "s", "xy": [5, 5], "p_good": 0.5, "sense_cost": 1.0, "land_cost": 1.0,
                       "truth": "clear"}]}

dtypes = st.one_of(hnp.floating_dtypes(), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(),
                   hnp.boolean_dtypes(), hnp.complex_number_dtypes(), st.just(np.dtype("U3")),
                   st.just(np.dtype([("a", "f4"), ("b", "i2")])))
arrays = dtypes.flatmap(lambda d: hnp.arrays(d, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6)))


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def _png(a: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", a)
    assert ok
    return buf.tobytes()


images = st.one_of(
    hnp.arrays(st.sampled_from([np.uint8, np.uint16]), hnp.array_shapes(min_dims=2, max_dims=2, min_side=1,
                                                                        max_side=8)),
    hnp.arrays(np.uint8, st.tuples(st.integers(1, 6), st.integers(1, 6), st.sampled_from([3, 4]))),
).map(_png)

heightmaps = st.one_of(
    arrays.map(lambda a: (".npy", _npy(a))),
    arrays.map(_npy).flatmap(byte_garbage).map(lambda b: (".npy", b)),
    images.map(lambda b: (".png", b)),
    images.flatmap(byte_garbage).map(lambda b: (".png", b)),
    st.tuples(st.sampled_from([".npy", ".png"]), st.binary(max_size=64)),
)


class Stderr:
    """What is written to file descriptor 2 (C libraries included) while inside."""

    def __enter__(self):
        self._file = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, *exc):
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode(errors="replace")
        self._file.close()


def load_and_check(suffix: str, data: bytes) -> str | None:
    with tempfile.TemporaryDirectory() as folder:
        hm = Path(folder) / f"map{suffix}"
        hm.write_bytes(data)
        path = Path(folder) / "hm.toml"
        path.write_text(to_toml({**SCENARIO, "world": {**SCENARIO["world"], "heightmap": hm.name}}))
        msg = None
        with Stderr() as err, warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning printed is a line more on stderr
            try:
                scenario = load_scenario(path)
            except Exception as exc:  # noqa: BLE001 - the property says which exceptions are allowed
                msg = check_input_error(exc, path)
                assert "world.heightmap" in msg, msg
            else:
                terrain = build_terrain(scenario)
        assert err.text == "", f"written to stderr: {err.text!r}"
        assert files_in(Path(folder)) == {hm.name, "hm.toml"}
        if msg is None:
            z = terrain.heights_m
            assert np.isfinite(z).all() and z.min() >= 0 and z.max() <= 4.0 + 1e-9, (z.min(), z.max())
        return msg


# Found by the fuzzer: a structured or complex .npy raised TypeError or warned (ComplexWarning); heights of
# +-1e308 passed (their span overflows: NaN terrain); a PNG with a broken CRC made libpng print to stderr.
@given(heightmaps)
@example((".npy", _npy(np.zeros((3, 3), dtype=[("a", "f4"), ("b", "i2")]))))
@example((".npy", _npy(np.ones((3, 3), dtype=complex))))
@example((".npy", _npy(np.array([[-1e308, 1e308], [0.0, 0.0]]))))
@example((".png", bytes(_png(np.zeros((4, 4), np.uint8))[:16]) + (100000).to_bytes(4, "big")
          + bytes(_png(np.zeros((4, 4), np.uint8))[20:])))
def test_a_heightmap_is_accepted_as_finite_terrain_or_is_one_line_naming_world_heightmap(case):
    load_and_check(*case)
