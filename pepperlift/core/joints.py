"""Facts about Pepper's right arm that every layer shares (a leaf module: it imports nothing of this package).

The four controlled joints in action order, with qiBullet 1.4.6's URDF limits, the three of them that place
the hand (RHand only opens and closes it), and the limits of the joints held still.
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

#: The joints held still while the arm moves (the head aims the camera; elbow and wrist yaw are fixed), with
#: qiBullet 1.4.6's URDF limits rounded inwards to two decimals (rad).
HELD_LIMITS = {
    "HeadPitch": (-0.70, 0.63),
    "HeadYaw": (-2.08, 2.08),
    "RElbowYaw": (-2.08, 2.08),
    "RWristYaw": (-1.82, 1.82),
}


def clip_to_limits(joint: str, angle: float) -> float:
    """``angle`` clipped to ``joint``'s limits."""
    low, high = ARM_LIMITS[joint]
    return float(np.clip(angle, low, high))


#: How far the closing fingers move sideways (world y, m) per radian at the demo's grasp pose (RShoulderPitch 0.5,
#: the arm straight), measured with the simulator's forward kinematics (tests/test_demonstrations.py): RShoulderRoll
#: turns them outwards (a more negative roll, -y), RElbowRoll brings them inwards (+y). A cube displaced sideways by
#: dy is reached by turning the shoulder roll by dy / ROLL_REACH (the capture's grasps and the demonstrations aim so).
#: Their reach ahead (x) is all but fixed: the straight arm's fingers end about 1.5 cm past the red cube's nominal x.
ROLL_REACH = 0.43
ELBOW_REACH = 0.23
