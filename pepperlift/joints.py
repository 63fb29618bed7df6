"""Facts about Pepper's right arm that every layer shares (a leaf module: it imports nothing of this package).

The four controlled joints in action order, with qiBullet 1.4.6's URDF limits, and the three of them
that place the hand (RHand only opens and closes it).
"""

from __future__ import annotations

import numpy as np

#: The four controlled right-arm joints, in action order.
ARM_JOINTS = ("RShoulderPitch", "RElbowRoll", "RHand", "RShoulderRoll")
#: The joints that place the hand, in action order (every joint but RHand).
POSE_JOINTS = tuple(joint for joint in ARM_JOINTS if joint != "RHand")
#: qiBullet 1.4.6's URDF limits (rad; RHand: hand opening, 0.02 closed).
ARM_LIMITS = {
    "RShoulderPitch": (-2.08567, 2.08567),
    "RElbowRoll": (0.00872665, 1.56207),
    "RHand": (0.02, 0.98),
    "RShoulderRoll": (-1.56207, -0.00872665),
}


def clip_to_limits(joint: str, angle: float) -> float:
    """``angle`` clipped to ``joint``'s limits."""
    low, high = ARM_LIMITS[joint]
    return float(np.clip(angle, low, high))
