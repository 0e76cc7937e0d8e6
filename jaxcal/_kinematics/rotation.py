"""Rotations and directions (radians, right-handed frames).

Orientation convention used throughout jaxcal: a platform orientation is the triple of angles
``(alpha, beta, gamma)`` of the intrinsic x-y'-z'' sequence,

    R = Rx(alpha) @ Ry(beta) @ Rz(gamma),

so ``gamma`` is the last rotation, about the platform normal (the platform's own z axis): the
platform normal ``R @ e_z`` depends on ``alpha`` and ``beta`` only. The parametrisation is regular
for ``|beta| < pi/2``.
"""

import jax.numpy as jnp


def rotation_x(angle):
    """Rotation matrix (3, 3) about x by ``angle`` (rad)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.array([[one, zero, zero], [zero, c, -s], [zero, s, c]])


def rotation_y(angle):
    """Rotation matrix (3, 3) about y by ``angle`` (rad)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.array([[c, zero, s], [zero, one, zero], [-s, zero, c]])


def rotation_z(angle):
    """Rotation matrix (3, 3) about z by ``angle`` (rad)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.array([[c, -s, zero], [s, c, zero], [zero, zero, one]])


def rotation_from_angles(angles):
    """``Rx(alpha) @ Ry(beta) @ Rz(gamma)`` (3, 3) from ``angles = (alpha, beta, gamma)`` (3,), rad."""
    # The product written out entry by entry: elementwise code that fuses under vmap, in
    # forward and reverse mode (two 3 x 3 products were batched matmuls; written out as
    # products and sums, they slowed reverse mode through the design studies by 1.5x).
    ca, sa = jnp.cos(angles[0]), jnp.sin(angles[0])
    cb, sb = jnp.cos(angles[1]), jnp.sin(angles[1])
    cg, sg = jnp.cos(angles[2]), jnp.sin(angles[2])
    return jnp.stack([
        jnp.stack([cb * cg, -cb * sg, sb]),
        jnp.stack([ca * sg + sa * sb * cg, ca * cg - sa * sb * sg, -sa * cb]),
        jnp.stack([sa * sg - ca * sb * cg, sa * cg + ca * sb * sg, ca * cb]),
    ])


def angles_from_rotation(rotation):
    """Inverse of :func:`rotation_from_angles`: (3, 3) rotation -> (alpha, beta, gamma) (3,), rad.

    ``beta`` is taken in (-pi/2, pi/2); ``alpha`` and ``gamma`` in (-pi, pi].
    """
    r = rotation
    alpha = jnp.arctan2(-r[1, 2], r[2, 2])
    beta = jnp.arctan2(r[0, 2], jnp.sqrt(r[1, 2] ** 2 + r[2, 2] ** 2))
    gamma = jnp.arctan2(-r[0, 1], r[0, 0])
    return jnp.stack([alpha, beta, gamma])


def axis_angle_rotation(axis, angle):
    """Rotation (3, 3) by ``angle`` (rad) about the unit vector ``axis`` (3,) (Rodrigues)."""
    k = jnp.array(
        [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
    )
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def direction_from_tilts(tilts):
    """Unit vector (3,) ``Rx(tilts[0]) @ Ry(tilts[1]) @ e_z``: a nearly vertical direction.

    Two tilt angles (rad) about x and y; regular at the vertical, where azimuth/elevation is not.
    """
    ca, sa = jnp.cos(tilts[0]), jnp.sin(tilts[0])
    cb, sb = jnp.cos(tilts[1]), jnp.sin(tilts[1])
    return jnp.stack([sb, -sa * cb, ca * cb])  # written out, as rotation_from_angles


def direction_from_azimuth_elevation(azimuth_elevation):
    """Unit vector (3,) from azimuth (about z, from x) and elevation (from the xy plane), rad.

    Regular away from the vertical: use it for nearly horizontal axes.
    """
    azimuth, elevation = azimuth_elevation[0], azimuth_elevation[1]
    return jnp.stack(
        [
            jnp.cos(elevation) * jnp.cos(azimuth),
            jnp.cos(elevation) * jnp.sin(azimuth),
            jnp.sin(elevation),
        ]
    )


def rigid_alignment(source, target, ok):
    """``(rotation (3, 3), translation (3,))`` of the rigid motion that brings the points
    ``source`` (N, 3) closest to ``target`` (N, 3) in least squares, over the rows ``ok`` (N,)
    (Kabsch: the SVD of the centred cross-covariance, reflections excluded)."""
    weight = ok / jnp.maximum(jnp.sum(ok), 1)
    source_mean, target_mean = weight @ source, weight @ target
    covariance = ((source - source_mean) * weight[:, None]).T @ (target - target_mean)
    u, _, vt = jnp.linalg.svd(covariance)
    flip = jnp.sign(jnp.linalg.det(vt.T @ u.T))
    rotation = vt.T @ jnp.diag(jnp.array([1.0, 1.0, flip])) @ u.T
    return rotation, target_mean - rotation @ source_mean
