"""What "landable" means: the footprint, its zones and the checks, in one place.

The truth label (the simulation side, on the exact geometry sampled onto a
raster) and the assessor (on the measured map) both judge a touchdown point
with `judge`, so the two can differ only by measurement error, which the
assessor's margins cover. This module knows nothing of lidar, maps or truth.
"""
from __future__ import annotations

from dataclasses import dataclass

from perception.config import require_range

# The touchdown position error allowance the footprint keeps (its margin). Not a free constant: it is
# sized from the mission's measured touchdown error (docs/perception.md, "The touchdown allowance"): the
# regression missions come down 0.02-0.14 mm off in calm air, 1.2 cm with sensor noise
# (paper_blocked_first) and 5.5 cm in 4 m/s wind with 1.5 m/s gusts (windy_crate), so 5 cm was short;
# 6 cm is the gust error rounded up to the cm. tests/integration/test_touchdown_allowance.py fails when
# a regression mission's error exceeds it.
TOUCHDOWN_ALLOWANCE_M = 0.06


@dataclass(frozen=True)
class Footprint:
    """The vehicle's landing geometry, all heights above the plane through the feet bottoms.

    Built by the simulation side from the vehicle model (its feet and the
    lowest parts of the airframe); perception only sees these numbers.
    """

    feet_radius_m: float          # horizontal distance of the foot centres from the vehicle axis
    foot_radius_m: float          # contact radius of one foot
    belly_clearance_m: float      # lowest airframe part inside the feet ring
    rotor_radius_m: float         # outermost airframe extent (rotor tips)
    rotor_clearance_m: float      # lowest airframe part outside the feet ring
    margin_m: float = TOUCHDOWN_ALLOWANCE_M  # touchdown position error allowance, added to the radii

    def __post_init__(self) -> None:
        require_range("footprint.feet_radius_m", self.feet_radius_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.foot_radius_m", self.foot_radius_m, 0.0, self.feet_radius_m)
        require_range("footprint.belly_clearance_m", self.belly_clearance_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.rotor_radius_m", self.rotor_radius_m, self.feet_radius_m, 20.0)
        require_range("footprint.rotor_clearance_m", self.rotor_clearance_m, 0.0, 10.0, lo_open=True)
        require_range("footprint.margin_m", self.margin_m, 0.0, 5.0)

    @property
    def belly_radius_m(self) -> float:
        return max(0.0, self.feet_radius_m - self.foot_radius_m - self.margin_m)

    @property
    def feet_outer_radius_m(self) -> float:
        return self.feet_radius_m + self.foot_radius_m + self.margin_m

    @property
    def radius_m(self) -> float:
        """Outer radius of everything checked."""
        return max(self.rotor_radius_m + self.margin_m, self.feet_outer_radius_m)
