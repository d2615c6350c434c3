"""Independent plain-Python (float64) geometry for checking the simulator: rays against segments,
convex polygons against each other. Written from first principles, sharing no code with irldrive."""

from __future__ import annotations

import math


def rectangle_corners(
    cx: float, cy: float, heading: float, length: float, width: float
) -> list[tuple[float, float]]:
    """Corners of a rectangle centred at (cx, cy), rotated by heading, counter-clockwise."""
    c, s = math.cos(heading), math.sin(heading)
    out = []
    for lx, ly in (
        (length / 2, width / 2),
        (-length / 2, width / 2),
        (-length / 2, -width / 2),
        (length / 2, -width / 2),
    ):
        out.append((cx + c * lx - s * ly, cy + s * lx + c * ly))
    return out


def polygon_edges(
    corners: list[tuple[float, float]],
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    return [(corners[i], corners[(i + 1) % len(corners)]) for i in range(len(corners))]


def ray_segment(
    ox: float, oy: float, angle: float, a: tuple[float, float], b: tuple[float, float]
) -> float | None:
    """Distance along the ray to segment ab, None if they do not meet (Cramer's rule)."""
    dx, dy = math.cos(angle), math.sin(angle)
    ex, ey = b[0] - a[0], b[1] - a[1]
    denom = dx * (-ey) - dy * (-ex)
    if abs(denom) < 1e-15:
        return None
    rx, ry = a[0] - ox, a[1] - oy
    t = (rx * (-ey) - ry * (-ex)) / denom
    u = (dx * ry - dy * rx) / denom
    if t >= 0 and 0 <= u <= 1:
        return t
    return None


def point_in_convex(px: float, py: float, corners: list[tuple[float, float]]) -> bool:
    """Whether a point lies inside (or on) a counter-clockwise convex polygon."""
    for (ax, ay), (bx, by) in polygon_edges(corners):
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0:
            return False
    return True


def ray_distance(
    ox: float,
    oy: float,
    angle: float,
    road_width: float,
    boxes: list[list[tuple[float, float]]],
    max_distance: float,
    *,
    walls: bool = True,
) -> float:
    """Distance to the first wall (lines y=0, y=road_width; unless `walls` is False) or polygon
    outline, capped at max_distance."""
    best = max_distance
    for wall_y in (0.0, road_width) if walls else ():
        t = ray_segment(ox, oy, angle, (-1e6, wall_y), (1e6, wall_y))
        if t is not None:
            best = min(best, t)
    for corners in boxes:
        if point_in_convex(ox, oy, corners):
            return 0.0
        for a, b in polygon_edges(corners):
            t = ray_segment(ox, oy, angle, a, b)
            if t is not None:
                best = min(best, t)
    return best


def point_line_distance(px: float, py: float, ox: float, oy: float, angle: float) -> float:
    """Distance from a point to the infinite line through (ox, oy) with direction angle."""
    return abs(math.cos(angle) * (py - oy) - math.sin(angle) * (px - ox))


def segments_intersect(p1, p2, q1, q2) -> bool:  # type: ignore[no-untyped-def]
    def orient(a, b, c):  # type: ignore[no-untyped-def]
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0)


def convex_polygons_meet(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> bool:
    """Whether two convex polygons touch or overlap: an edge crossing or one inside the other."""
    for p1, p2 in polygon_edges(a):
        for q1, q2 in polygon_edges(b):
            if segments_intersect(p1, p2, q1, q2):
                return True
    return point_in_convex(*a[0], b) or point_in_convex(*b[0], a)
