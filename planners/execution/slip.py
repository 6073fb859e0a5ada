"""Where the cuff sits on the forearm, estimated from what the robot measures.

The cuff sensor (or the robot's wrist force/torque sensor with the arm's model) measures the
forearm's grasp frame in the gripper's: ``offset`` (3,) [m], x along the forearm toward the
wrist. A cuff that slid along the forearm shows as an offset along x that stays when the force
falls; a compliant cuff under load shows small offsets in every direction. The estimate takes
the along-forearm part as the slip: the cuff now holds the forearm ``slip`` nearer the elbow
than the grasp the plan assumed, i.e. at ``distance_from_elbow - slip``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SlipEstimate:
    """One estimate of the cuff's place.

    Attributes:
        slip_m: Estimated slide of the cuff along the forearm from the scene's grasp, toward the
            elbow positive [m].
        grasp_distance_m: The grasp's estimated distance from the elbow [m].
        across_m: The offset's part across the forearm, not explained by a slide [m].
    """

    slip_m: float
    grasp_distance_m: float
    across_m: float


def estimate_slip(
    offset_in_robot_frame_m: np.ndarray, scene_grasp_distance_m: float
) -> SlipEstimate:
    """The slip that explains the measured ``offset_in_robot_frame_m`` (3,) [m] of the forearm's
    grasp frame (at the scene's grasp) in the gripper's frame."""
    o = np.asarray(offset_in_robot_frame_m, dtype=float)
    slip = float(o[0])
    return SlipEstimate(slip, scene_grasp_distance_m - slip, float(np.linalg.norm(o[1:])))
