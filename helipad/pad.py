"""Pad model: the metric geometry of an "H in a circle" pad and its profiles.

Pad frame: origin at the pad centre, ``x`` to the right of the upright H,
``y`` towards the bottom of the upright H, ``z`` into the ground (so a nadir
camera at yaw 0 over the pad has its X, Y, Z axes aligned with the pad's).
All lengths are metres; grey levels are 0-255.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class PadSpec:
    """Geometry, colours and detector acceptance ranges of one pad design.

    Attributes
    ----------
    name : str
        Profile name.
    ring_outer_radius_m, ring_inner_radius_m : float
        Outer and inner radius of the bright ring.
    h_height_m, h_width_m : float
        Overall height (along the bars) and width (across the bars) of the H.
    h_stroke_m : float
        Width of each vertical bar of the H.
    h_crossbar_m : float
        Height of the crossbar of the H.
    ground_size_m : float
        Side of the dark square the ring and H are painted on.
    h_gray, ring_gray, ground_gray : int
        Nominal grey levels of the H, the ring and the dark ground.
    center_tolerance : float
        Paper section 2.4: the diagonal intersection of the 4 outermost corners
        and the H centroid must lie within this fraction of the radius of the
        circle centre (the paper's 8.25 %).
    area_ratio_min, area_ratio_max : float
        Paper section 2.4: accepted range of (H area) / (area enclosed by the
        detected circle). The paper's pad: 0.2 to 0.4.
    """

    name: str
    ring_outer_radius_m: float
    ring_inner_radius_m: float
    h_height_m: float
    h_width_m: float
    h_stroke_m: float
    h_crossbar_m: float
    ground_size_m: float
    h_gray: int = 235
    ring_gray: int = 235
    ground_gray: int = 25
    center_tolerance: float = 0.0825
    area_ratio_min: float = 0.2
    area_ratio_max: float = 0.4

    def __post_init__(self) -> None:
        if not 0 < self.ring_inner_radius_m < self.ring_outer_radius_m:
            raise ValueError("ring radii must satisfy 0 < inner < outer")
        if not 0 < 2 * self.h_stroke_m < self.h_width_m:
            raise ValueError("h_stroke_m must be positive and less than half of h_width_m")
        if not 0 < self.h_crossbar_m < self.h_height_m:
            raise ValueError("h_crossbar_m must be positive and less than h_height_m")
        half_diag = 0.5 * float(np.hypot(self.h_width_m, self.h_height_m))
        if half_diag >= self.ring_inner_radius_m:
            raise ValueError("the H must fit inside the ring")
        if self.ground_size_m < 2 * self.ring_outer_radius_m:
            raise ValueError("ground_size_m must contain the ring")
        if not 0 < self.area_ratio_min < self.area_ratio_max:
            raise ValueError("area ratio range must satisfy 0 < min < max")

    @property
    def h_area_m2(self) -> float:
        """Area of the H: two bars and the crossbar between them."""
        inner_w = self.h_width_m - 2 * self.h_stroke_m
        return 2 * self.h_stroke_m * self.h_height_m + inner_w * self.h_crossbar_m

    def h_vertices_m(self) -> NDArray[np.float64]:
        """The 12 vertices of the H outline, ``(12, 2)`` in the pad frame.

        Walks the outline clockwise as seen from above (x right, y down),
        starting at the top-left corner of the left bar. This is construction
        order, not the paper's label order (see ``corners_m``).
        """
        w, h = self.h_width_m / 2, self.h_height_m / 2
        xi = w - self.h_stroke_m  # x of the inner edge of each bar
        c = self.h_crossbar_m / 2
        return np.array(
            [
                [-w, -h], [-xi, -h], [-xi, -c], [xi, -c], [xi, -h], [w, -h],
                [w, h], [xi, h], [xi, c], [-xi, c], [-xi, h], [-w, h],
            ],
            dtype=np.float64,
        )  # fmt: skip

    def corners_m(self) -> NDArray[np.float64]:
        """The 12 corners in the paper's label order (section 3), ``(12, 2)``.

        The order is whatever the detector's own labelling gives for the
        upright pad, so the reference features and detections agree by
        construction.
        """
        from helipad.corners import label_corners  # the one labelling rule

        labelled = label_corners(self.h_vertices_m(), center=np.zeros(2))
        if not labelled:
            raise RuntimeError(f"pad {self.name!r}: its own H does not label")
        return labelled.corners

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (for YAML/JSON files written outside the library)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PadSpec:
        """Build from a plain dict, rejecting unknown or missing keys by name."""
        if not isinstance(data, dict):
            raise ValueError(f"pad profile must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        extra = set(data) - known
        if extra:
            raise ValueError(f"unknown pad profile field(s): {', '.join(sorted(extra))}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ValueError(f"bad pad profile: {exc}") from None


#: A bold pad like the paper's figure 1: H area / inner-circle area = 0.26.
PAPER = PadSpec(
    name="paper",
    ring_outer_radius_m=0.36,
    ring_inner_radius_m=0.30,
    h_height_m=0.36,
    h_width_m=0.27,
    h_stroke_m=0.09,
    h_crossbar_m=0.09,
    ground_size_m=0.80,
)

PROFILES: dict[str, PadSpec] = {PAPER.name: PAPER}


def get_profile(name: str) -> PadSpec:
    """A built-in profile by name."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(
            f"unknown pad profile {name!r}; built-in: {', '.join(sorted(PROFILES))}"
        ) from None
