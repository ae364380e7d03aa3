"""Parts -> triangles and Wavefront files: the single place that knows each shape's geometry.

Two consumers need the same geometry: the open3d code (occupancy, ray casting, visibility) calls
:func:`part_triangles` / :func:`instance_triangles`, and the SAPIEN builder loads :func:`part_visual_file`.
Both are generated here from the same unit meshes, so what the agent sees is what the geometry checks use.

Shapes (``Part.size`` semantics in :class:`~vista_mani.envs.scenes.spec.Part`):

* ``box`` / ``cylinder`` (axis = local +z, centred) / ``sphere``: centred on the part origin.
* ``mesh`` with a procedural name, scaled per axis by ``Part.size``:

  - ``"ellipsoid"``: unit sphere, so ``size`` gives the three radii;
  - ``"lathe:<profile>"``: a surface of revolution about +z from :data:`LATHE_PROFILES`
    (radius <= 1, base at z = 0, top at z = 1, so ``size = (rx, ry, height)``);
  - ``"torus:<minor/major ratio>"``: a ring of major radius 1 around +z, centred;
  - ``"pkg:<python package>/<relative path>"``: a mesh file shipped inside an installed package
    (loaded with trimesh at run time, never copied into the repository).

All procedural meshes are closed (watertight) so inside/outside queries work.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from vista_mani.envs.scenes.assets.textures import TEXTURE_REPEAT_M, encode_png, texture_image
from vista_mani.envs.scenes.spec import Instance, Part, part_world_matrix

MESH_FORMAT_VERSION = 1
SEGMENTS = 24  # around the axis of cylinders, spheres and lathes


# ----------------------------------------------------------------------------- lathe profiles
def _open_top(outer: list[tuple[float, float]], thickness: float, depth: float) -> np.ndarray:
    """Close an outer profile (axis at the bottom -> rim at z=1) into a hollow vessel with an open top."""
    inner = [(max(r - thickness, 0.02), z) for r, z in outer if z >= 1.0 - depth and r > thickness]
    inner = inner[::-1]
    return np.array(outer + inner + [(0.0, 1.0 - depth)])


def _curve(fn, n: int, z0: float, z1: float) -> list[tuple[float, float]]:
    return [(float(fn(t)), z0 + (z1 - z0) * t) for t in np.linspace(0.0, 1.0, n)]


def _bowl() -> np.ndarray:
    outer = [(0.0, 0.0), (0.42, 0.0), (0.44, 0.07)]
    outer += _curve(lambda t: 0.46 + 0.54 * math.sin(t * math.pi / 2) ** 0.8, 10, 0.08, 1.0)[1:]
    inner = _curve(lambda t: 0.93 * math.sin(t * math.pi / 2) ** 0.7, 10, 0.14, 1.0)[::-1]
    return np.array(outer + [(0.965, 1.0)] + inner[1:-1] + [(0.0, 0.14)])


LATHE_PROFILES: dict[str, np.ndarray] = {
    "bowl": _bowl(),
    "mug": _open_top([(0.0, 0.0), (0.94, 0.0), (1.0, 0.04), (1.0, 1.0)], 0.12, 0.9),
    "bin": _open_top([(0.0, 0.0), (0.86, 0.0), (0.9, 0.03), (1.0, 0.96), (1.0, 1.0)], 0.06, 0.95),
    "pot": np.array(
        [(0.0, 0.0), (0.7, 0.0), (0.72, 0.03), (0.92, 0.84), (1.0, 0.86), (1.0, 1.0), (0.9, 1.0)]
        + [(0.88, 0.9), (0.0, 0.9)]
    ),
    "bat": np.array(
        [(0.0, 0.0), (0.72, 0.0), (0.78, 0.012), (0.7, 0.03), (0.36, 0.045), (0.36, 0.3)]
        + [
            (0.46, 0.45),
            (0.72, 0.6),
            (0.92, 0.72),
            (1.0, 0.82),
            (1.0, 0.97),
            (0.85, 1.0),
            (0.0, 1.0),
        ]
    ),
    "bottle": np.array(
        [(0.0, 0.0), (0.9, 0.0), (1.0, 0.04), (1.0, 0.68), (0.8, 0.8), (0.5, 0.88), (0.45, 0.9)]
        + [(0.45, 1.0), (0.0, 1.0)]
    ),
    "bell": np.array(
        [(0.0, 0.0)] + [(math.cos(a), math.sin(a)) for a in np.linspace(0, math.pi / 2, 7)]
    ),
    "cone": np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]),
    "vase_amphora": _open_top(
        [(0.0, 0.0), (0.5, 0.0), (0.55, 0.03), (0.85, 0.2), (1.0, 0.38), (0.92, 0.55)]
        + [(0.6, 0.74), (0.42, 0.86), (0.45, 0.95), (0.56, 1.0)],
        0.08,
        0.3,
    ),
    "vase_bulb": _open_top(
        [(0.0, 0.0), (0.55, 0.0), (0.6, 0.02)]
        + [
            (0.3 + 0.7 * math.sin(a), 0.02 + 0.55 * (1 - math.cos(a)) / 2)
            for a in np.linspace(0.3, 3.0, 8)
        ]
        + [(0.32, 0.7), (0.28, 0.85), (0.34, 1.0)],
        0.08,
        0.3,
    ),
    "vase_cylinder": _open_top(
        [(0.0, 0.0), (0.85, 0.0), (0.9, 0.02), (0.92, 0.6), (1.0, 1.0)], 0.08, 0.8
    ),
    "vase_trumpet": _open_top(
        [(0.0, 0.0), (0.7, 0.0), (0.72, 0.04), (0.5, 0.12), (0.36, 0.4), (0.45, 0.75), (1.0, 1.0)],
        0.08,
        0.4,
    ),
}


# ----------------------------------------------------------------------------- unit meshes
def _fix_orientation(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Flip all faces if the signed volume is negative, so normals point outwards."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return f[:, ::-1].copy() if vol < 0 else f


def lathe_mesh(profile: np.ndarray, segments: int = SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """Welded surface of revolution of ``profile`` (rows (r, z)) about +z; points with r = 0 are poles."""
    th = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    cos, sin = np.cos(th), np.sin(th)
    verts: list[np.ndarray] = []
    rings: list[np.ndarray | int] = []
    n = 0
    for r, z in profile:
        if r <= 1e-9:
            verts.append(np.array([[0.0, 0.0, z]]))
            rings.append(n)
            n += 1
        else:
            verts.append(np.stack([r * cos, r * sin, np.full(segments, z)], axis=1))
            rings.append(np.arange(n, n + segments))
            n += segments
    faces = []
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        if isinstance(a, int) and isinstance(b, int):
            continue
        if isinstance(a, int):
            faces.append(np.stack([np.full(segments, a), b, np.roll(b, -1)], axis=1))
        elif isinstance(b, int):
            faces.append(np.stack([a, np.full(segments, b), np.roll(a, -1)], axis=1))
        else:
            a1, b1 = np.roll(a, -1), np.roll(b, -1)
            faces.append(np.stack([a, b, b1], axis=1))
            faces.append(np.stack([a, b1, a1], axis=1))
    v = np.concatenate(verts).astype(np.float64)
    f = np.concatenate(faces).astype(np.int32)
    return v, _fix_orientation(v, f)


def box_mesh(sx: float, sy: float, sz: float) -> tuple[np.ndarray, np.ndarray]:
    """Welded 8-vertex box centred on the origin."""
    c = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    v = c * np.array([sx, sy, sz])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]]
        + [[2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],
        dtype=np.int32,
    )
    return v, _fix_orientation(v, f)


def torus_mesh(
    ratio: float, segments: int = SEGMENTS, tube: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    th = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ph = np.linspace(0, 2 * np.pi, tube, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    rr = 1.0 + ratio * np.cos(p)
    v = np.stack([rr * np.cos(t), rr * np.sin(t), ratio * np.sin(p)], axis=-1).reshape(-1, 3)
    idx = np.arange(segments * tube).reshape(segments, tube)
    i1, j1 = np.roll(idx, -1, axis=0), np.roll(idx, -1, axis=1)
    ij = np.roll(i1, -1, axis=1)
    f = np.concatenate(
        [np.stack([idx, i1, ij], -1).reshape(-1, 3), np.stack([idx, ij, j1], -1).reshape(-1, 3)]
    ).astype(np.int32)
    return v, _fix_orientation(v, f)


def _sphere_profile(n: int = 12) -> np.ndarray:
    a = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def _package_file(name: str) -> Path:
    import importlib.util

    pkg, _, rel = name[len("pkg:") :].partition("/")
    spec = importlib.util.find_spec(pkg)
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError(f"mesh {name!r}: package {pkg!r} is not installed")
    path = Path(list(spec.submodule_search_locations)[0]) / rel
    if not path.is_file():
        raise FileNotFoundError(f"mesh {name!r}: {path} does not exist")
    return path


@lru_cache(maxsize=256)
def unit_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The unscaled mesh behind a ``mesh`` part name (see the module docstring)."""
    if name == "ellipsoid":
        p = _sphere_profile()
        p[0, 0] = p[-1, 0] = 0.0
        return lathe_mesh(p)
    if name.startswith("lathe:"):
        key = name.split(":", 1)[1]
        if key not in LATHE_PROFILES:
            raise KeyError(
                f"mesh {name!r}: unknown lathe profile (known: {sorted(LATHE_PROFILES)})"
            )
        return lathe_mesh(LATHE_PROFILES[key])
    if name.startswith("torus:"):
        return torus_mesh(float(name.split(":", 1)[1]))
    if name.startswith("pkg:"):
        import trimesh

        m = trimesh.load(_package_file(name), force="mesh")
        return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int32)
    raise KeyError(f"unknown mesh name {name!r}")


# ----------------------------------------------------------------------------- triangles
@lru_cache(maxsize=8)
def _unit_primitive(shape: str) -> tuple[np.ndarray, np.ndarray]:
    if shape == "box":
        return box_mesh(1.0, 1.0, 1.0)
    if shape == "cylinder":  # radius 1, z in [-0.5, 0.5]
        return lathe_mesh(np.array([(0.0, -0.5), (1.0, -0.5), (1.0, 0.5), (0.0, 0.5)]))
    p = _sphere_profile()
    p[0, 0] = p[-1, 0] = 0.0
    return lathe_mesh(p)


def part_triangles(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Triangles ``(V (n,3) float64, F (m,3) int32)`` of ``part`` in the PART frame, size applied.

    Closed, outward-oriented meshes (box: 8 vertices; cylinder/sphere: 24 segments around the axis).
    The returned arrays are fresh copies (safe to modify).
    """
    if part.shape == "mesh":
        v, f = unit_mesh(part.mesh)
        scale = np.asarray(part.size, dtype=np.float64)
    else:
        v, f = _unit_primitive(part.shape)
        if part.shape == "box":
            scale = np.asarray(part.size, dtype=np.float64)
        elif part.shape == "cylinder":
            scale = np.array([part.size[0], part.size[0], part.size[1]], dtype=np.float64)
        else:
            scale = np.full(3, float(part.size[0]))
    return v * scale, f.copy()


def _transform(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    return v @ m[:3, :3].T + m[:3, 3]


def instance_triangles(inst: Instance) -> tuple[np.ndarray, np.ndarray]:
    """All parts of ``inst`` merged into one triangle mesh in WORLD coordinates."""
    vs, fs, n = [], [], 0
    for part in inst.parts:
        v, f = part_triangles(part)
        vs.append(_transform(v, part_world_matrix(inst, part)))
        fs.append(f + n)
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs).astype(np.int32)


def instance_local_bounds(inst: Instance) -> np.ndarray:
    """(2, 3) min/max corners of ``inst``'s geometry in its own (instance) frame."""
    pts = [_transform(part_triangles(p)[0], p.local_matrix()) for p in inst.parts]
    allp = np.concatenate(pts)
    return np.stack([allp.min(0), allp.max(0)])


# ----------------------------------------------------------------------------- visual files
def cache_dir() -> Path:
    """Where generated .obj/.mtl/.png files live (``$VISTA_MANI_CACHE`` or ~/.cache/vista_mani/meshes)."""
    d = os.environ.get("VISTA_MANI_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "vista_mani", "meshes"
    )
    p = Path(d)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _box_visual(part: Part, repeat: float):
    """24-vertex box with flat normals and planar UVs in metres / ``repeat``."""
    sx, sy, sz = part.size
    h = np.array([sx, sy, sz]) / 2
    vs, ns, uvs, fs = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            corners = []
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis] = sign * h[axis]
                p[u_ax] = cu * h[u_ax]
                p[v_ax] = cv * h[v_ax]
                corners.append(p)
            n0 = len(vs)
            for p in corners:
                vs.append(p)
                nn = np.zeros(3)
                nn[axis] = sign
                ns.append(nn)
                uvs.append([p[u_ax] / repeat, p[v_ax] / repeat])
            quad = [[n0, n0 + 1, n0 + 2], [n0, n0 + 2, n0 + 3]]
            nrm = np.zeros(3)
            nrm[axis] = sign
            a, b, c = (np.array(vs[i]) for i in quad[0])
            if np.dot(np.cross(b - a, c - a), nrm) < 0:
                quad = [q[::-1] for q in quad]
            fs.extend(quad)
    return np.array(vs), np.array(ns), np.array(uvs), np.array(fs, dtype=np.int32)


def _smooth_visual(part: Part, repeat: float):
    """Triangles from :func:`part_triangles` with area-weighted vertex normals and cylindrical UVs.

    Hard creases (angle > 45 deg) are split so rims and cylinder caps are not shaded as if rounded.
    """
    v, f = part_triangles(part)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = np.linalg.norm(fn, axis=1, keepdims=True)
    fn_unit = fn / np.maximum(area, 1e-20)
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-20)
    # split corners whose face normal deviates strongly from the smooth normal
    out_v, out_n, out_f = list(v), list(vn), f.copy()
    for fi in range(len(f)):
        for k in range(3):
            vi = f[fi, k]
            if np.dot(vn[vi], fn_unit[fi]) < 0.7 and area[fi, 0] > 0:
                out_v.append(v[vi])
                out_n.append(fn_unit[fi])
                out_f[fi, k] = len(out_v) - 1
    vv, nn = np.array(out_v), np.array(out_n)
    ang = np.arctan2(vv[:, 1], vv[:, 0])
    rad = np.hypot(vv[:, 0], vv[:, 1]).max() + 1e-9
    uv = np.stack([(ang + np.pi) * rad / repeat, vv[:, 2] / repeat], axis=1)
    return vv, nn, uv, out_f


_MATERIAL_SPECULAR = {
    "matte": (0.05, 5),
    "plastic": (0.3, 40),
    "metal": (0.6, 80),
    "wood": (0.1, 10),
    "glass": (0.8, 120),
    "fabric": (0.02, 2),
    "ceramic": (0.4, 60),
}


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _visual_key(part: Part) -> str:
    key = {
        "v": MESH_FORMAT_VERSION,
        "shape": part.shape,
        "size": [round(float(s), 6) for s in part.size],
        "mesh": part.mesh,
        "texture": part.texture,
        "color": [round(float(c), 4) for c in part.color],
        "material": part.material,
    }
    return hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]


def part_visual_file(part: Part) -> str | None:
    """Path of a Wavefront .obj for ``part`` (in the PART frame), or None if a SAPIEN primitive suffices.

    None for untextured box/cylinder/sphere parts: build those with SAPIEN's primitive builders (remember
    SAPIEN cylinders run along +x, ours along +z). Otherwise the .obj (plus .mtl and, for textured parts, a
    .png repeating every ``TEXTURE_REPEAT_M`` metres) is written atomically into :func:`cache_dir` under a
    content-hash name, so reruns reuse it. The geometry is already scaled: load it with
    ``builder.add_visual_from_file(path, pose=<part pose in the actor frame>, scale=(1, 1, 1))``.
    """
    if part.shape in ("box", "cylinder", "sphere") and part.texture is None:
        return None
    d = cache_dir()
    stem = _visual_key(part)
    obj_path = d / f"{stem}.obj"
    if obj_path.exists():
        return str(obj_path)
    repeat = TEXTURE_REPEAT_M.get(part.texture or "", 1.0)
    if part.shape == "box":
        v, n, uv, f = _box_visual(part, repeat)
    else:
        v, n, uv, f = _smooth_visual(part, repeat)
    ks, ns = _MATERIAL_SPECULAR.get(part.material, (0.1, 10))
    r, g, b, a = part.color
    mtl = ["newmtl m0", f"Ns {ns}", f"Ks {ks:.3f} {ks:.3f} {ks:.3f}", f"d {a:.4f}", "illum 2"]
    if part.texture:
        _atomic_write(d / f"{stem}.png", encode_png(texture_image(part.texture, part.color[:3])))
        mtl += ["Kd 1.0 1.0 1.0", f"map_Kd {stem}.png"]
    else:
        mtl += [f"Kd {r:.4f} {g:.4f} {b:.4f}"]
    _atomic_write(d / f"{stem}.mtl", ("\n".join(mtl) + "\n").encode())
    lines = [f"mtllib {stem}.mtl", "o part", "usemtl m0"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {s:.5f} {t:.5f}" for s, t in uv]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in n]
    lines += [
        f"f {a + 1}/{a + 1}/{a + 1} {b + 1}/{b + 1}/{b + 1} {c + 1}/{c + 1}/{c + 1}"
        for a, b, c in f
    ]
    _atomic_write(obj_path, ("\n".join(lines) + "\n").encode())
    return str(obj_path)
