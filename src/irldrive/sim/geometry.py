"""Rays and rectangles: the geometry under the sensors and the collision test.

Other cars are axis-aligned rectangles (they drive straight); the agent is an oriented rectangle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_TINY = 1e-12


def ray_box_distance(
    ox: jax.Array,
    oy: jax.Array,
    angle: jax.Array,
    cx: jax.Array,
    cy: jax.Array,
    half_length: float,
    half_width: float,
    max_distance: float,
) -> jax.Array:
    """Distance along a ray to an axis-aligned box (slab method), max_distance if it misses.

    The ray starts at (ox, oy) with direction angle `angle` (rad); the box is centred at (cx, cy) with
    half extents (half_length, half_width) in x and y. A ray starting inside the box reads 0. Shapes
    broadcast: e.g. angle (n_rays, 1) against cx (1, n_boxes) gives (n_rays, n_boxes).
    """
    return ray_box_distance_dir(
        ox, oy, jnp.cos(angle), jnp.sin(angle), cx, cy, half_length, half_width, max_distance
    )


def ray_box_distance_dir(
    ox: jax.Array,
    oy: jax.Array,
    dx: jax.Array,
    dy: jax.Array,
    cx: jax.Array,
    cy: jax.Array,
    half_length: float,
    half_width: float,
    max_distance: float,
) -> jax.Array:
    """`ray_box_distance` for a ray given by its unit direction (dx, dy) instead of its angle.

    The sensors compute the directions of all rays from one sine and cosine of the heading, and each
    ray's reciprocal direction once for all boxes (broadcast dx, dy as (n_rays, 1)).
    """
    # Replace an exactly zero direction component by a tiny one of the same sign: the slab is then
    # either hit at +-inf-like times (ray outside it) or spans the whole ray (ray inside it).
    inv_dx = 1.0 / jnp.where(jnp.abs(dx) < _TINY, _TINY, dx)
    inv_dy = 1.0 / jnp.where(jnp.abs(dy) < _TINY, _TINY, dy)
    tx1, tx2 = (cx - half_length - ox) * inv_dx, (cx + half_length - ox) * inv_dx
    ty1, ty2 = (cy - half_width - oy) * inv_dy, (cy + half_width - oy) * inv_dy
    t_near = jnp.maximum(jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2))
    t_far = jnp.minimum(jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2))
    hit = (t_far >= jnp.maximum(t_near, 0.0)) & (t_near <= max_distance)
    return jnp.where(hit, jnp.clip(t_near, 0.0, max_distance), max_distance)


def ray_walls_distance(oy: jax.Array, angle: jax.Array, road_width: float, max_distance: float) -> jax.Array:
    """Distance along a ray from height oy to the wall y = 0 or y = road_width, capped at max_distance."""
    return ray_walls_distance_dir(oy, jnp.sin(angle), road_width, max_distance)


def ray_walls_distance_dir(oy: jax.Array, dy: jax.Array, road_width: float, max_distance: float) -> jax.Array:
    """`ray_walls_distance` for a ray whose unit direction has y component dy."""
    to_right = jnp.where(dy < -_TINY, -oy / jnp.where(dy < -_TINY, dy, -1.0), max_distance)
    to_left = jnp.where(dy > _TINY, (road_width - oy) / jnp.where(dy > _TINY, dy, 1.0), max_distance)
    return jnp.clip(jnp.minimum(to_right, to_left), 0.0, max_distance)


def oriented_half_extent_y(heading: jax.Array, half_length: float, half_width: float) -> jax.Array:
    """Half the y-extent of a rectangle rotated by `heading` (m)."""
    return half_length * jnp.abs(jnp.sin(heading)) + half_width * jnp.abs(jnp.cos(heading))


def obb_aabb_gap(
    x: jax.Array,
    y: jax.Array,
    heading: jax.Array,
    half_length: float,
    half_width: float,
    cx: jax.Array,
    cy: jax.Array,
    box_half_length: float,
    box_half_width: float,
) -> jax.Array:
    """The largest gap (m) along the four separating axes (SAT) between a rectangle rotated by
    `heading` and an axis-aligned box: > 0 where they are apart, <= 0 where they touch or overlap.
    Shapes broadcast between (x, y, heading) and (cx, cy).
    """
    c, s = jnp.cos(heading), jnp.sin(heading)
    ddx, ddy = cx - x, cy - y
    # Box axes x and y.
    r_x = half_length * jnp.abs(c) + half_width * jnp.abs(s)
    r_y = half_length * jnp.abs(s) + half_width * jnp.abs(c)
    gap_x = jnp.abs(ddx) - (r_x + box_half_length)
    gap_y = jnp.abs(ddy) - (r_y + box_half_width)
    # The rotated rectangle's axes u = (c, s) and v = (-s, c).
    r_u = box_half_length * jnp.abs(c) + box_half_width * jnp.abs(s)
    r_v = box_half_length * jnp.abs(s) + box_half_width * jnp.abs(c)
    gap_u = jnp.abs(ddx * c + ddy * s) - (half_length + r_u)
    gap_v = jnp.abs(-ddx * s + ddy * c) - (half_width + r_v)
    return jnp.maximum(jnp.maximum(gap_x, gap_y), jnp.maximum(gap_u, gap_v))
