"""A laser tracker's line of sight to a reflector on the 3-PRS's tool, for

    jaxcal design poses --model 3prs --poses 20 --visible docs/examples/laser_tracker_sight.py:visible ...

The tracker stands at ``TRACKER`` in the base frame (m); the reflector (a cat's eye at the
tool point, 0.1 m below the platform centre) faces down the tool axis and returns the beam
only where the beam's incidence, the angle between the line to the tracker and the
reflector's axis, is at most ``MAX_INCIDENCE`` (rad). ``visible`` gets the nominal machine's
platform poses (C, 6: x, y, z in m, alpha, beta, gamma in rad, R = Rx(alpha) Ry(beta)
Rz(gamma)) and returns which of them the tracker sees.
"""

import numpy as np

TRACKER = np.array([0.6, 0.0, -1.5])  # m, base frame
MAX_INCIDENCE = np.deg2rad(25.0)  # rad
REFLECTOR = np.array([0.0, 0.0, -0.1])  # m, platform frame (the 3-PRS's tool point)


def _rotations(angles):
    a, b, g = angles[:, 0], angles[:, 1], angles[:, 2]
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rx = np.stack([one, zero, zero, zero, ca, -sa, zero, sa, ca], axis=-1).reshape(-1, 3, 3)
    ry = np.stack([cb, zero, sb, zero, one, zero, -sb, zero, cb], axis=-1).reshape(-1, 3, 3)
    rz = np.stack([cg, -sg, zero, sg, cg, zero, zero, zero, one], axis=-1).reshape(-1, 3, 3)
    return rx @ ry @ rz


def visible(poses):
    """(C,) whether the tracker sees the reflector at each platform pose of ``poses`` (C, 6)."""
    rotation = _rotations(poses[:, 3:])
    reflector = poses[:, :3] + rotation @ REFLECTOR
    facing = -rotation[:, :, 2]  # down the tool axis
    beam = TRACKER - reflector
    cosine = np.sum(beam * facing, axis=-1) / np.linalg.norm(beam, axis=-1)
    return cosine >= np.cos(MAX_INCIDENCE)
