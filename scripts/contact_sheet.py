"""Render a contact sheet of first-person views (the agent's own camera) from several val scenes.

    .venv/bin/python scripts/contact_sheet.py --split val --scenes 6 --out docs/contact_sheet_val.png

For every room of each scene the camera stands at the navigable lattice point of that room farthest from
its centre among those with >= 0.6 m clearance (an open corner view) and faces the centre (yaw rounded to 30 deg), as a person entering would.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("LP_NUM_THREADS", "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="val")
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--out", default="docs/contact_sheet_val.png")
    args = ap.parse_args()

    import cv2
    import gymnasium as gym
    import numpy as np
    from mani_skill.utils.wrappers import CPUGymWrapper

    import vista_mani.envs  # noqa: F401
    from vista_mani.envs.geometry import scene_geometry
    from vista_mani.envs.observation import policy_observation
    from vista_mani.envs.scenes import splits
    from vista_mani.envs.scenes.catalog import get_scene

    env = CPUGymWrapper(
        gym.make("VistaObjectNav-v1", split=args.split, width=args.size, height=args.size)
    )
    tiles = []
    for scene_id in splits.scene_ids(args.split)[: args.scenes]:
        scene = get_scene(scene_id)
        geom = scene_geometry(scene.to_json())
        pts = geom.lattice_points()
        tgt = scene.targets()[0]
        for room in scene.rooms:
            x0, y0, x1, y1 = room.bounds
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            inside = pts[(pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)]
            if len(inside) == 0:
                continue
            clear = np.array([geom.lookup(geom.clearance, *p) for p in inside])
            open_pts = inside[clear >= min(0.6, clear.max())]  # not squeezed against furniture
            far = open_pts[np.argmax(np.hypot(open_pts[:, 0] - cx, open_pts[:, 1] - cy))]
            yaw = int(round(math.degrees(math.atan2(cy - far[1], cx - far[0])) / 30.0) * 30) % 360
            ep = {
                "id": f"sheet_{scene_id}_{room.id}",
                "scene": scene_id,
                "split": args.split,
                "task": "objectnav",
                "object_type": tgt.category,
                "target_instance_id": tgt.id,
                "target_position": list(tgt.position),
                "initial_position": {"x": float(far[0]), "y": float(far[1]), "z": 0.0},
                "initial_orientation": yaw,
                "initial_horizon": 0,
                "shortest_path": [],
                "shortest_path_length": 1.0,
            }
            obs, _ = env.reset(seed=0, options={"episode": ep})
            img = np.ascontiguousarray(policy_observation(obs)["rgb"])
            label = f"{scene_id} {room.type.replace('_', ' ')}"
            cv2.rectangle(img, (0, 0), (img.shape[1], 18), (0, 0, 0), -1)
            cv2.putText(
                img, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA
            )
            tiles.append(img)
    env.close()
    cols = 5
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + cols], axis=1) for i in range(0, len(tiles), cols)]
    sheet = np.concatenate(rows, axis=0)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    cv2.imwrite(args.out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({len(tiles)} tiles)")


if __name__ == "__main__":
    main()
