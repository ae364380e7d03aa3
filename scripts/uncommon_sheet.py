"""Preview sheet of the 12 uncommon-object models (4 x 3 tiles, medium size, fixed seed).

    .venv/bin/python scripts/uncommon_sheet.py --out docs/uncommon_objects.png

Each tile ray casts the model's triangles with open3d (one geometry per part, so every part keeps its
colour) and shades them with Lambert lighting; the camera stands ~1.4 m away looking slightly down, with
the field of view chosen to frame the object. No renderer (SAPIEN/Vulkan) is needed.
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def render_parts(parts, size: int = 256, dist: float = 1.4, azim: float = 0.6, elev: float = 0.35):
    """Lambert-shaded uint8 RGB image (size x size) of ``parts`` (object frame, z up)."""
    import open3d as o3d

    from vista_mani.envs.scenes.assets.meshes import part_triangles

    scene = o3d.t.geometry.RaycastingScene()
    colours = {}
    pts = []
    for p in parts:
        v, f = part_triangles(p)
        m = p.local_matrix()
        v = v @ m[:3, :3].T + m[:3, 3]
        pts.append(v)
        gid = scene.add_triangles(v.astype(np.float32), f.astype(np.uint32))
        colours[gid] = np.asarray(p.color[:3], dtype=np.float32)
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2
    fwd = np.array(
        [math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev)]
    )
    eye = centre + dist * fwd
    fov = math.degrees(2 * math.atan(radius * 1.1 / dist))
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        fov_deg=fov,
        center=centre.tolist(),
        eye=eye.tolist(),
        up=[0.0, 0.0, 1.0],
        width_px=size,
        height_px=size,
    )
    ans = scene.cast_rays(rays)
    # open3d's pinhole rays come out rotated by 180 deg for a +z up vector: turn them upright
    t = ans["t_hit"].numpy()[::-1, ::-1]
    ids = ans["geometry_ids"].numpy()[::-1, ::-1]
    nrm = ans["primitive_normals"].numpy()[::-1, ::-1]
    dirs = rays.numpy()[::-1, ::-1, 3:]
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    nrm = np.where((np.sum(nrm * dirs, -1) > 0)[..., None], -nrm, nrm)  # face the camera
    light = np.array([0.4, 0.3, 0.85]) + 0.5 * fwd
    light /= np.linalg.norm(light)
    lam = np.clip(np.sum(nrm * light, -1), 0.0, 1.0)
    img = np.full((size, size, 3), 0.82, dtype=np.float32)
    hit = np.isfinite(t)
    lut = np.zeros((max(colours) + 2, 3), dtype=np.float32)
    for gid, c in colours.items():
        lut[gid] = c
    base = lut[np.where(hit, ids, 0).astype(np.int64)]
    shade = 0.35 + 0.65 * lam
    img[hit] = (base * shade[..., None])[hit]
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/uncommon_objects.png")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", default="medium")
    args = ap.parse_args()

    import cv2

    from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
    from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES, build_uncommon
    from vista_mani.envs.scenes.spec import Instance

    tiles = []
    for i, cat in enumerate(UNCOMMON_CATEGORIES):
        parts, attrs = build_uncommon(cat, np.random.default_rng(args.seed + i), args.size)
        tile = render_parts(parts)
        lo, hi = instance_local_bounds(Instance("t", "target", cat, (0, 0, 0), 0.0, parts))
        h = hi - lo
        tile = cv2.cvtColor(tile, cv2.COLOR_RGB2BGR)
        cv2.putText(tile, cat, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        label = f"{h[0]:.2f}x{h[1]:.2f}x{h[2]:.2f} m {attrs['color']}"
        cv2.putText(
            tile, label, (6, 248), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (40, 40, 40), 1, cv2.LINE_AA
        )
        tiles.append(tile)
    rows = [np.concatenate(tiles[r * 4 : (r + 1) * 4], axis=1) for r in range(3)]
    sheet = np.concatenate(rows, axis=0)
    cv2.imwrite(args.out, sheet)
    print(f"wrote {args.out} {sheet.shape[1]}x{sheet.shape[0]}")


if __name__ == "__main__":
    main()
