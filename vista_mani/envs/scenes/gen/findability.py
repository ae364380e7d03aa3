"""The last check of a layout: every target can be won from the main navigable area."""

from __future__ import annotations

import numpy as np

from vista_mani.envs.scenes.gen.errors import SceneGenerationError, TargetNotFindable
from vista_mani.envs.scenes.spec import SceneSpec

MIN_GOAL_CELLS = 10
"""A target must be seen from at least this many 5 cm cells of the main navigable area (0.025 m^2)."""
VIEW_PROBES = 10  # cells of the goal region from which the target's pixels are counted
MIN_GOOD_VIEWS = 2  # of the probes, at least this many must see the target well


def check_targets_findable(spec: SceneSpec) -> None:
    """Reject a layout in which some target cannot be won from the main navigable area.

    A target counts as findable when at least :data:`MIN_GOAL_CELLS` cells of the largest connected
    navigable component lie within 0.85 m of it (the follower's margin inside the 1.0 m success
    distance) with line of sight from the camera height. Without this check, an apple deep on a high
    shelf could sit where no agent can ever succeed, and the data set would silently lose episodes.
    """
    # geometry loads open3d: imported here so that generating a spec alone stays light
    from vista_mani.envs.geometry import geometric_target_pixels, min_target_pixels, scene_geometry
    from vista_mani.envs.oracle import ORACLE_MARGIN, view_towards

    # built through the cache, so the environment and the data set generator reuse this geometry
    geom = scene_geometry(spec.to_json())
    labels = geom.components
    if labels.max() == 0:
        raise SceneGenerationError(f"{spec.scene_id}: no navigable area")
    main = labels == (np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    for inst in spec.targets():
        ti = spec.instance_index(inst.id)
        region = geom.goal_region(ti, 1.0, ORACLE_MARGIN) & main
        cells = np.stack(np.nonzero(region), axis=1)
        if len(cells) < MIN_GOAL_CELLS:
            raise TargetNotFindable(
                f"{spec.scene_id}: target {inst.id} cannot be seen from the main area", inst.id
            )
        samples = geom.target_samples(ti)
        center = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
        good = 0
        for x, y in geom.frame.to_world(
            cells[np.linspace(0, len(cells) - 1, VIEW_PROBES).astype(int)]
        ):
            yaw, horizon = view_towards(center, x, y, geom.camera_height, 30.0, 30.0)
            px = geometric_target_pixels(geom, ti, x, y, yaw, horizon, 224, 224, 90.0, scale=0.5)
            good += px >= 2 * min_target_pixels(224, 224)
        if good < MIN_GOOD_VIEWS:
            raise TargetNotFindable(
                f"{spec.scene_id}: target {inst.id} shows too few pixels from nearby", inst.id
            )
