"""What an episode is, task by task: the constants that define success and scoring for each task.

The env classes, the episode generators and the evaluation's scorers read these names, so a rule such
as R2R's 3.0 m success radius is written once.
"""

from __future__ import annotations

OBJECTNAV_SUCCESS_DISTANCE = 1.0
"""ObjectNav / described objects: horizontal distance (m) from the agent's axis to the target's surface."""

R2R_SUCCESS_DISTANCE = 3.0
"""R2R routes: success = Stop with geodesic distance to the goal < this (m, strict)."""

R2R_NDTW_THRESHOLD = 3.0
"""R2R routes: the distance threshold d_th (m) of nDTW / SDTW."""
