"""Pad model: the metric geometry of an "H in a circle" pad and its profiles.

Pad frame: origin at the pad centre, ``x`` to the right of the upright H,
``y`` towards the bottom of the upright H, ``z`` into the ground (so a nadir
camera at yaw 0 over the pad has its X, Y, Z axes aligned with the pad's).
All lengths are metres; grey levels and colours are 0-255.

Appearance (docs/architecture.md §7.1): the H and ring are lighter or darker than the
disc they are painted on (``marking``, from the grey levels), the disc is a
square or a round sheet of its own colour against the surroundings, and an
optional colour projection (``projection_bgr``) maps a BGR frame to the grey
image the detector looks at, with H and ring bright and the disc dark
(``helipad.appearance.pad_gray``). Every appearance field is optional: a
profile without them is the bright-on-dark grey pad of the paper.

The paper's area check (section 2.4) compares the H's area with "the area
enclosed by the circle". Here "the circle" is the ring's INNER edge, radius
``ring_inner_radius_m``: ``area_ratio = h_area / (pi * ring_inner_radius_m**2)``.
Every profile, ``acceptance_from_geometry`` and the detector use that one
convention.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, Literal, TypedDict, cast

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
        circle), where the circle is the ring's inner edge (module docstring):
        ``h_area_m2 / (pi * ring_inner_radius_m**2)``, see ``area_ratio``.
        The paper's pad: 0.2 to 0.4.
    h_bgr, ring_bgr, ground_bgr : (int, int, int) or None
        Nominal BGR colours of the H, the ring and the disc; ``None``: the
        grey level in all three channels.
    ground_shape : {"square", "round"}
        The disc the H and ring are painted on: a square of side
        ``ground_size_m`` or a round sheet of that diameter.
    projection_bgr : (float, float, float) or None
        Weights over B, G, R of the colour projection that best separates H
        and ring (bright) from the disc (dark), see ``helipad.appearance``;
        ``None``: the frame's grey levels, inverted when ``marking`` is "dark".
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
    h_bgr: tuple[int, int, int] | None = None
    ring_bgr: tuple[int, int, int] | None = None
    ground_bgr: tuple[int, int, int] | None = None
    ground_shape: Literal["square", "round"] = "square"
    projection_bgr: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        for f in fields(self):
            if f.name.endswith("_m") or f.name in (
                "center_tolerance",
                "area_ratio_min",
                "area_ratio_max",
            ):
                value = getattr(self, f.name)
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ValueError(f"{f.name} must be a number, got {value!r}")
                if not math.isfinite(value):
                    raise ValueError(f"{f.name} must be finite, got {value!r}")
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
        if not 0 < self.center_tolerance < 1:
            raise ValueError(f"center_tolerance must lie in (0, 1), got {self.center_tolerance}")
        for name in ("h_gray", "ring_gray", "ground_gray"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise ValueError(f"{name} must be an int grey level in 0..255, got {value!r}")
        lighter = self.h_gray > self.ground_gray and self.ring_gray > self.ground_gray
        darker = self.h_gray < self.ground_gray and self.ring_gray < self.ground_gray
        if not (lighter or darker):
            raise ValueError(
                "h_gray and ring_gray must both be brighter, or both darker, than ground_gray"
            )
        self._check_appearance()

    def _check_appearance(self) -> None:
        for name in ("h_bgr", "ring_bgr", "ground_bgr"):
            value = getattr(self, name)
            if value is None:
                continue
            if (
                not isinstance(value, list | tuple)
                or len(value) != 3
                or any(
                    isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255
                    for v in value
                )
            ):
                raise ValueError(
                    f"{name} must be None or 3 ints in 0..255 (B, G, R), got {value!r}"
                )
            object.__setattr__(self, name, tuple(value))  # lists from YAML; hashable
        if self.ground_shape not in GROUND_SHAPES:
            raise ValueError(
                f"ground_shape must be one of {', '.join(GROUND_SHAPES)}, got {self.ground_shape!r}"
            )
        w = self.projection_bgr
        if w is None:
            return
        if (
            not isinstance(w, list | tuple)
            or len(w) != 3
            or any(
                isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
                for v in w
            )
            or not any(w)
        ):
            raise ValueError(
                f"projection_bgr must be None or 3 finite weights, not all 0, got {w!r}"
            )
        object.__setattr__(self, "projection_bgr", tuple(float(v) for v in w))
        marks = [self.color_bgr(part) for part in ("h", "ring")]
        disc = float(np.dot(w, self.color_bgr("ground")))
        if any(float(np.dot(w, m)) <= disc for m in marks):
            raise ValueError("projection_bgr must make the H and ring brighter than the disc")

    @property
    def marking(self) -> Literal["light", "dark"]:
        """Whether the H and ring are lighter or darker than the disc (grey levels)."""
        return "light" if self.h_gray > self.ground_gray else "dark"

    @property
    def stroke_weight(self) -> Literal["thin", "bold"]:
        """ "bold" when a bar of the H is at least a fifth of its width (the paper's
        pad: a third), else "thin" (the real mat: 0.15)."""
        return "bold" if self.h_stroke_m >= BOLD_STROKE_FRAC * self.h_width_m else "thin"

    def color_bgr(self, part: Literal["h", "ring", "ground"]) -> tuple[int, int, int]:
        """The BGR colour of ``part``: its ``*_bgr`` field, else its grey level thrice."""
        if part not in ("h", "ring", "ground"):
            raise ValueError(f"part must be 'h', 'ring' or 'ground', got {part!r}")
        bgr = getattr(self, f"{part}_bgr")
        if bgr is not None:
            return tuple(bgr)
        g = getattr(self, f"{part}_gray")
        return (g, g, g)

    @property
    def h_area_m2(self) -> float:
        """Area of the H: two bars and the crossbar between them."""
        return h_area_m2(self.h_height_m, self.h_width_m, self.h_stroke_m, self.h_crossbar_m)

    @property
    def area_ratio(self) -> float:
        """The paper's area-check value for this pad: H area / inner-circle area."""
        return self.h_area_m2 / (math.pi * self.ring_inner_radius_m**2)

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
                [-w, -h],
                [-xi, -h],
                [-xi, -c],
                [xi, -c],
                [xi, -h],
                [w, -h],
                [w, h],
                [xi, h],
                [xi, c],
                [-xi, c],
                [-xi, h],
                [-w, h],
            ],
            dtype=np.float64,
        )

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
        """Plain-dict form (for YAML/JSON files written outside the library).

        Appearance fields left at their defaults are omitted, so a grey
        profile's file is what it was before they existed; tuples become lists.
        """
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if key in _APPEARANCE_DEFAULTS and value == _APPEARANCE_DEFAULTS[key]:
                continue
            out[key] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PadSpec:
        """Build from a plain dict, rejecting unknown or missing keys by name."""
        if not isinstance(data, dict):
            raise ValueError(f"pad profile must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        extra = set(data) - known
        if extra:
            raise ValueError(f"unknown pad profile field(s): {', '.join(sorted(map(str, extra)))}")
        required = {f.name for f in fields(cls) if f.default is MISSING}
        missing = required - set(data)
        if missing:
            raise ValueError(f"missing pad profile field(s): {', '.join(sorted(missing))}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ValueError(f"bad pad profile: {exc}") from None


#: The optional appearance fields and their defaults (``to_dict`` omits these).
_APPEARANCE_DEFAULTS: dict[str, Any] = {
    "h_bgr": None,
    "ring_bgr": None,
    "ground_bgr": None,
    "ground_shape": "square",
    "projection_bgr": None,
}

#: Shapes of the disc the H and ring are painted on.
GROUND_SHAPES = ("square", "round")

#: ``stroke_weight``: a bar at least this fraction of the H's width is "bold".
BOLD_STROKE_FRAC = 0.2


def h_area_m2(h_height_m: float, h_width_m: float, h_stroke_m: float, h_crossbar_m: float) -> float:
    """Area of an H of two bars and a crossbar between them, square metres."""
    return 2 * h_stroke_m * h_height_m + (h_width_m - 2 * h_stroke_m) * h_crossbar_m


#: Default relative margin of ``acceptance_from_geometry`` around the nominal
#: area ratio: wide enough for the H area a thresholded, blurred, JPEG'd view
#: measures and for a circle fitted anywhere between the ring's inner edge and
#: its middle, narrow enough to keep a bare ring (ratio ~0) and a filled disc
#: (~1) far outside. The measurements behind it: docs/pads.md.
AREA_RATIO_MARGIN = 0.4

#: Paper section 2.4's centre tolerance, a fraction of the circle radius.
PAPER_CENTER_TOLERANCE = 0.0825


class AcceptanceDict(TypedDict):
    """``Acceptance.as_dict``: the ``PadSpec`` fields of the same names."""

    area_ratio_min: float
    area_ratio_max: float
    center_tolerance: float


@dataclass(frozen=True)
class Acceptance:
    """Detector acceptance ranges for one pad (paper section 2.4)."""

    area_ratio_min: float
    area_ratio_max: float
    center_tolerance: float

    def as_dict(self) -> AcceptanceDict:
        return cast(AcceptanceDict, asdict(self))


def acceptance_from_geometry(
    ring_inner_radius_m: float,
    h_height_m: float,
    h_width_m: float,
    h_stroke_m: float,
    h_crossbar_m: float,
    *,
    margin: float = AREA_RATIO_MARGIN,
    center_tolerance: float = PAPER_CENTER_TOLERANCE,
) -> Acceptance:
    """The elimination checks' ranges implied by a pad's geometry.

    ``area_ratio`` is the H area over the ring's inner disc (module
    docstring); the accepted range is ``nominal * (1 - margin)`` to
    ``nominal * (1 + margin)``. The centre tolerance stays the paper's 8.25 %
    unless given: on the real mat the H centroid sits within 1.2 % of the
    ring radius from the ring centre, so the paper's value has room to spare.

    Parameters
    ----------
    ring_inner_radius_m, h_height_m, h_width_m, h_stroke_m, h_crossbar_m : float
        Geometry as in ``PadSpec``, metres (any common unit works: only
        ratios matter).
    margin : float
        Relative half-width of the accepted area-ratio range, in (0, 1).
    center_tolerance : float
        Accepted centre offsets as a fraction of the circle radius.

    Returns
    -------
    Acceptance
    """
    values = {
        "ring_inner_radius_m": ring_inner_radius_m,
        "h_height_m": h_height_m,
        "h_width_m": h_width_m,
        "h_stroke_m": h_stroke_m,
        "h_crossbar_m": h_crossbar_m,
    }
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    if not 0 < margin < 1:
        raise ValueError(f"margin must lie in (0, 1), got {margin!r}")
    if not 0 < center_tolerance < 1:
        raise ValueError(f"center_tolerance must lie in (0, 1), got {center_tolerance!r}")
    area = h_area_m2(h_height_m, h_width_m, h_stroke_m, h_crossbar_m)
    nominal = area / (math.pi * ring_inner_radius_m**2)
    return Acceptance(
        area_ratio_min=round(nominal * (1 - margin), 4),
        area_ratio_max=round(nominal * (1 + margin), 4),
        center_tolerance=center_tolerance,
    )


#: A bold pad like the paper's figure 1: H area / inner-circle area = 0.258,
#: inside the paper's own 0.2-0.4, which this profile keeps as its range.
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
#: The profile every service and command uses when none is named.
DEFAULT_PAD = PAPER.name


class _Geometry(TypedDict):
    """The ``PadSpec`` geometry fields of the ring and the H, metres."""

    ring_outer_radius_m: float
    ring_inner_radius_m: float
    h_height_m: float
    h_width_m: float
    h_stroke_m: float
    h_crossbar_m: float


def _acceptance(geometry: _Geometry) -> AcceptanceDict:
    """``acceptance_from_geometry`` of a profile's ring and H."""
    return acceptance_from_geometry(
        geometry["ring_inner_radius_m"],
        geometry["h_height_m"],
        geometry["h_width_m"],
        geometry["h_stroke_m"],
        geometry["h_crossbar_m"],
    ).as_dict()


# The thin-stroke commercial foldable mat of the real-frame data set, its
# proportions measured on its frames (how, and the figures: docs/pads.md). The
# absolute scale is assumed: a 1.0 m square mat, so r_in = 1.0 / 2.24 m.
_MAT_GEOMETRY: _Geometry = {
    "ring_outer_radius_m": 0.495,
    "ring_inner_radius_m": 0.446,
    "h_height_m": 0.442,
    "h_width_m": 0.330,
    "h_stroke_m": 0.048,
    "h_crossbar_m": 0.047,
}
MAT = PadSpec(
    name="mat",
    **_MAT_GEOMETRY,
    ground_size_m=1.0,
    h_gray=245,
    ring_gray=245,
    ground_gray=45,
    **_acceptance(_MAT_GEOMETRY),
)


def _gray_of(bgr: tuple[int, int, int]) -> int:
    """The grey level a BGR colour has in a grey frame (``cv2.COLOR_BGR2GRAY``)."""
    from helipad.appearance import LUMINANCE_BGR

    return round(float(np.dot(LUMINANCE_BGR, bgr)))


def _designed(
    name: str,
    *,
    ring_m: tuple[float, float],
    h_m: tuple[float, float, float, float],
    ground_size_m: float,
    marking_bgr: tuple[int, int, int],
    ground_bgr: tuple[int, int, int],
    **appearance: Any,
) -> PadSpec:
    """A profile from a design whose H and ring share one colour (``marking_bgr``).

    ``ring_m`` is the ring's (outer, inner) radius, ``h_m`` the H's (height, width,
    stroke, crossbar), metres; grey levels, projection and acceptance ranges follow.
    """
    from helipad.appearance import projection_from_colors

    geometry: _Geometry = {
        "ring_outer_radius_m": ring_m[0],
        "ring_inner_radius_m": ring_m[1],
        "h_height_m": h_m[0],
        "h_width_m": h_m[1],
        "h_stroke_m": h_m[2],
        "h_crossbar_m": h_m[3],
    }
    colour = max(max(c) - min(c) for c in (marking_bgr, ground_bgr)) > 25  # a chromatic pad
    return PadSpec(
        name=name,
        **geometry,
        ground_size_m=ground_size_m,
        h_gray=_gray_of(marking_bgr),
        ring_gray=_gray_of(marking_bgr),
        ground_gray=_gray_of(ground_bgr),
        projection_bgr=projection_from_colors(marking_bgr, ground_bgr) if colour else None,
        h_bgr=marking_bgr,
        ring_bgr=marking_bgr,
        ground_bgr=ground_bgr,
        **appearance,
        **_acceptance(geometry),
    )


#: The common foldable landing pad: a white H and ring on a round orange
#: disc of 0.8 m (the usual 75-80 cm size), the ring's outer edge 6 cm in from
#: the disc's; bold strokes (a fifth of the ring's inner diameter is the H's
#: width). Colours are those of safety-orange nylon in daylight. The
#: projection is along white minus orange, mostly blue and green: orange is
#: dark there (62 of 255), white bright (235), grey ground in between (~150).
ORANGE = _designed(
    "orange",
    ring_m=(0.34, 0.30),
    h_m=(0.36, 0.26, 0.065, 0.065),
    ground_size_m=0.80,
    marking_bgr=(235, 235, 235),
    ground_bgr=(30, 105, 230),
    ground_shape="round",
)

#: A pad printed black on a white 0.6 m sheet (an A1 print trimmed square):
#: the marking is darker than its disc, so a grey frame is inverted for the
#: detector (``helipad.appearance``); no colour is needed to separate them.
PRINT = _designed(
    "print",
    ring_m=(0.27, 0.235),
    h_m=(0.30, 0.20, 0.05, 0.05),
    ground_size_m=0.60,
    marking_bgr=(25, 25, 25),
    ground_bgr=(232, 234, 235),
)

PROFILES: dict[str, PadSpec] = {p.name: p for p in (PAPER, MAT, ORANGE, PRINT)}
#: The profile ``DEFAULT_PAD`` names: what a pad argument left out stands for.
DEFAULT_PAD_SPEC = PROFILES[DEFAULT_PAD]


def get_profile(name: str) -> PadSpec:
    """A built-in profile by name."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(
            f"unknown pad profile {name!r}; built-in: {', '.join(sorted(PROFILES))}"
        ) from None
