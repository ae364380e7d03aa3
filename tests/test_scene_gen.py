"""Scene generator: validity of every shipped scene, determinism, splits/styles, meshes (no renderer)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from vista_mani.envs.scenes import splits, styles
from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets import meshes, textures
from vista_mani.envs.scenes.gen.furniture_plan import WALL_RULES, AcrossFrom, furniture_plan
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.gen.navigation import AGENT_RADIUS
from vista_mani.envs.scenes.gen.priors import PLACEMENT_PRIORS
from vista_mani.envs.scenes.gen.rects import Rect, footprint, rect_inside, rects_overlap
from vista_mani.envs.scenes.gen.targets import FLOOR_TARGET_GAP
from vista_mani.envs.scenes.spec import (
    FURNITURE_TYPES,
    ROOM_TYPES,
    TARGET_CATEGORIES,
    Instance,
    Part,
    SceneSpec,
)

ALL_IDS = [sid for sp in ("train", "val", "test") for sid in splits.scene_ids(sp)]
TOL = 1e-4


@pytest.fixture(scope="module")
def all_scenes() -> list[SceneSpec]:
    return [generate_scene(sid) for sid in ALL_IDS]


def test_split_sizes_and_ids():
    assert {k: len(splits.scene_ids(k)) for k in splits.SPLITS} == {
        "train": 60,
        "val": 15,
        "test": 10,
    }
    assert splits.scene_ids("mini") == ["val_000", "val_001"]
    assert splits.scene_ids("val")[3] == "val_003"
    with pytest.raises(ValueError):
        splits.scene_seed("val_015")


def test_seeds_disjoint_and_styles_held_out():
    seeds = {sp: {splits.scene_seed(s) for s in splits.scene_ids(sp)} for sp in splits.SPLITS}
    assert (
        not seeds["train"] & seeds["val"]
        and not seeds["train"] & seeds["test"]
        and not seeds["val"] & seeds["test"]
    )
    train = set(splits.split_styles("train"))
    train_colors = set().union(*(styles.style_colors(styles.get_style(n)) for n in train))
    train_variants = {
        (t, v) for n in train for t, vs in styles.get_style(n).variants.items() for v in vs
    }
    for sp in ("val", "test", "mini"):
        held = set(splits.split_styles(sp))
        assert held and not held & train
        for n in held:
            st = styles.get_style(n)
            assert not styles.style_colors(st) & train_colors, n
            assert not {(t, v) for t, vs in st.variants.items() for v in vs} & train_variants, n
    assert not set(splits.split_styles("val")) & set(splits.split_styles("test"))
    for st in styles.STYLES.values():
        for t, vs in st.variants.items():
            assert set(vs) <= set(fur.VARIANTS[t])


def test_scene_styles_follow_split(all_scenes):
    for s in all_scenes:
        assert s.style in splits.split_styles(s.split)
        for inst in s.instances:
            if inst.kind == "furniture":
                assert (
                    inst.attributes["variant"] in styles.get_style(s.style).variants[inst.category]
                )


@pytest.mark.parametrize("sid", ["train_000", "train_017", "val_000", "val_009", "test_004"])
def test_json_round_trip(sid):
    s = generate_scene(sid)
    back = SceneSpec.from_json(s.to_json())
    assert back == s
    assert back.to_json() == s.to_json()


def test_determinism():
    raw = generate_scene.__wrapped__
    for sid in ("train_005", "val_002", "test_007"):
        assert raw(sid).to_json() == raw(sid).to_json() == generate_scene(sid).to_json()


def test_rooms_and_targets(all_scenes):
    counts = set()
    for s in all_scenes:
        assert 1 <= len(s.rooms) <= 4
        counts.add(len(s.rooms))
        types = [r.type for r in s.rooms]
        assert all(t in ROOM_TYPES for t in types)
        assert len(set(types)) == len(types), s.scene_id
        if len(s.rooms) == 1:
            assert types == ["living_room"]
        for r in s.rooms:
            x0, y0, x1, y1 = r.bounds
            assert 2.9 <= x1 - x0 <= 8.6 and 2.9 <= y1 - y0 <= 8.6
        cats = sorted(i.category for i in s.targets())
        assert cats == sorted(TARGET_CATEGORIES), s.scene_id
        ids = [i.id for i in s.instances]
        assert len(ids) == len(set(ids))
        order = [({"structure": 0, "furniture": 1, "target": 2}[i.kind], i.id) for i in s.instances]
        assert order == sorted(order)
        for i in s.instances:
            if i.kind in ("furniture", "target"):
                assert i.room in {r.id for r in s.rooms}
            if i.kind == "furniture":
                assert i.category in FURNITURE_TYPES
        for t in s.targets():
            assert set(t.attributes) == {"color", "size", "material"}
            assert t.attributes["size"] in ("small", "medium", "large")
    assert counts == {1, 2, 3, 4}


def _wall_rects(s):
    out = []
    for inst in s.instances:
        if inst.category != "wall":
            continue
        for p in inst.parts:
            x, y = inst.position[0] + p.pos[0], inst.position[1] + p.pos[1]
            out.append(Rect(x, y, p.size[0] / 2, p.size[1] / 2))
    return out


def test_furniture_footprints(all_scenes):
    for s in all_scenes:
        walls = _wall_rects(s)
        furn = [i for i in s.instances if i.kind == "furniture"]
        assert len(furn) >= len(s.rooms)
        rects = [footprint(i) for i in furn]
        rooms = {r.id: r for r in s.rooms}
        for a, ra in zip(furn, rects, strict=True):
            assert rect_inside(ra, rooms[a.room].bounds), (s.scene_id, a.id)
            assert not any(rects_overlap(ra.grow(-TOL), w) for w in walls), (s.scene_id, a.id)
        for i in range(len(rects)):
            for j in range(i + 1, len(rects)):
                assert not rects_overlap(rects[i].grow(-TOL), rects[j]), (
                    s.scene_id,
                    furn[i].id,
                    furn[j].id,
                )
        # doorways keep a clear zone on both sides
        for d in s.doors:
            zone = (
                Rect(d.center[0], d.center[1], d.width / 2, 0.9)
                if d.axis == "x"
                else Rect(d.center[0], d.center[1], 0.9, d.width / 2)
            )
            assert not any(rects_overlap(zone, r.grow(-TOL)) for r in rects), s.scene_id


def test_targets_placement(all_scenes):
    for s in all_scenes:
        rooms = {r.id: r for r in s.rooms}
        furn = [i for i in s.instances if i.kind == "furniture"]
        floor_targets = []
        for t in s.targets():
            v, _ = meshes.instance_triangles(t)
            room = rooms[t.room]
            assert room.contains(float(v[:, 0].min()), float(v[:, 1].min()), -TOL)
            assert room.contains(float(v[:, 0].max()), float(v[:, 1].max()), -TOL)
            if t.support is None:
                assert abs(v[:, 2].min()) < TOL
                r = footprint(t)
                assert rect_inside(r, room.bounds, FLOOR_TARGET_GAP - TOL), (s.scene_id, t.id)
                assert not any(
                    rects_overlap(r, footprint(f), FLOOR_TARGET_GAP - 1e-3) for f in furn
                ), (s.scene_id, t.id)
                floor_targets.append(r)
            else:
                sup = s.instance(t.support)
                assert sup.kind == "furniture" and sup.room == t.room
                srfs = [q for q in fur.support_surfaces(sup) if abs(q.z - v[:, 2].min()) < TOL]
                assert srfs, (s.scene_id, t.id)
                ok = False
                for q in srfs:
                    uv = np.array([q.to_local(x, y) for x, y in v[:, :2]])
                    if np.all(np.abs(uv) <= np.array(q.half) + TOL):
                        ok = q.clearance > v[:, 2].max() - q.z
                assert ok, (s.scene_id, t.id)
        for i in range(len(floor_targets)):
            for j in range(i + 1, len(floor_targets)):
                assert not rects_overlap(floor_targets[i], floor_targets[j])
        # targets on the same support never overlap
        by_support: dict[tuple, list] = {}
        for t in s.targets():
            if t.support:
                by_support.setdefault((t.support, round(t.position[2], 4)), []).append(footprint(t))
        for rs in by_support.values():
            for i in range(len(rs)):
                for j in range(i + 1, len(rs)):
                    assert not rects_overlap(rs[i].grow(-TOL), rs[j].grow(-TOL))


def test_doors_connect_rooms(all_scenes):
    for s in all_scenes:
        ids = [r.id for r in s.rooms]
        if len(ids) > 1:
            assert len(s.doors) >= len(ids) - 1
        adj = {i: set() for i in ids}
        rooms = {r.id: r for r in s.rooms}
        for d in s.doors:
            assert 0.9 <= d.width <= 1.1
            a, b = (rooms[k] for k in d.rooms)
            adj[a.id].add(b.id)
            adj[b.id].add(a.id)
            # the doorway is an actual gap: no wall box crosses its centre line
            for w in _wall_rects(s):
                if w.hx * 2 > 0.2 and w.hy * 2 > 0.2:
                    continue
                seg = (
                    Rect(d.center[0], d.center[1], d.width / 2 - 0.01, 0.2)
                    if d.axis == "x"
                    else Rect(d.center[0], d.center[1], 0.2, d.width / 2 - 0.01)
                )
                assert not rects_overlap(seg, w), (s.scene_id, d)
        seen, todo = {ids[0]}, [ids[0]]
        while todo:
            for n in adj[todo.pop()]:
                if n not in seen:
                    seen.add(n)
                    todo.append(n)
        assert seen == set(ids), s.scene_id


def test_navigable(all_scenes):
    """Independent grid check: with the agent's radius, one component reaches every room and every target."""
    res = 0.05
    for s in all_scenes[::3]:
        x0, y0, x1, y1 = s.bounds
        xs = np.arange(x0 - 0.3, x1 + 0.3, res) + res / 2
        ys = np.arange(y0 - 0.3, y1 + 0.3, res) + res / 2
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        free = np.zeros_like(X, dtype=bool)
        for r in s.rooms:
            free |= (
                (X >= r.bounds[0]) & (X <= r.bounds[2]) & (Y >= r.bounds[1]) & (Y <= r.bounds[3])
            )
        for d in s.doors:
            if d.axis == "x":
                free |= (np.abs(X - d.center[0]) <= d.width / 2) & (np.abs(Y - d.center[1]) <= 0.1)
            else:
                free |= (np.abs(Y - d.center[1]) <= d.width / 2) & (np.abs(X - d.center[0]) <= 0.1)
        for inst in s.instances:
            if inst.kind == "furniture" or (inst.kind == "target" and inst.support is None):
                free &= ~footprint(inst).contains_points(X, Y)
        ok = ndimage.distance_transform_edt(free) * res > AGENT_RADIUS + res
        lab, _ = ndimage.label(ok)
        main = np.argmax(np.bincount(lab.ravel())[1:]) + 1
        comp = lab == main
        for r in s.rooms:
            inside = (
                (X >= r.bounds[0]) & (X <= r.bounds[2]) & (Y >= r.bounds[1]) & (Y <= r.bounds[3])
            )
            assert np.any(comp & inside), (s.scene_id, r.id)
        for t in s.targets():
            near = (X - t.position[0]) ** 2 + (Y - t.position[1]) ** 2 <= 1.0
            assert np.any(comp & near), (s.scene_id, t.id)


def test_priors_are_data():
    for cat in TARGET_CATEGORIES:
        assert PLACEMENT_PRIORS[cat]
        for room_type, support, w in PLACEMENT_PRIORS[cat]:
            assert (
                room_type in ROOM_TYPES
                and (support == "floor" or support in FURNITURE_TYPES)
                and w > 0
            )


@pytest.mark.parametrize("room_type", ROOM_TYPES)
def test_furniture_plans_refer_to_earlier_pieces(room_type):
    for draw in (0, 1):  # a bedroom's plan depends on one draw
        rng = np.random.default_rng(draw)
        for studio in (False, True):
            plan = furniture_plan(room_type, rng, studio)
            assert all(step.ftype in FURNITURE_TYPES and 0 < step.prob <= 1 for step in plan)
            for k, step in enumerate(plan):
                of = getattr(step.rule, "of", None)
                assert of is None or 0 <= of < k, (room_type, k, step)
                if isinstance(step.rule, AcrossFrom):
                    assert isinstance(plan[of].rule, WALL_RULES)  # it remembers its wall


def test_part_triangles(all_scenes):
    seen = set()
    for s in all_scenes[:20]:
        for inst in s.instances:
            for p in inst.parts:
                key = (p.shape, p.size, p.mesh)
                if key in seen:
                    continue
                seen.add(key)
                v, f = meshes.part_triangles(p)
                assert v.dtype == np.float64 and f.dtype == np.int32
                assert len(v) and len(f) and np.isfinite(v).all()
                assert f.min() >= 0 and f.max() < len(v)
        v, f = meshes.instance_triangles(s.instances[-1])
        assert np.isfinite(v).all() and len(f)


@pytest.mark.parametrize(
    "name",
    ["ellipsoid", "torus:0.22"] + [f"lathe:{k}" for k in meshes.LATHE_PROFILES],
)
def test_unit_meshes_watertight(name):
    v, f = meshes.unit_mesh(name)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert set(counts.tolist()) == {2}
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0  # outward orientation


def test_primitive_geometry_matches_size():
    v, _ = meshes.part_triangles(Part("cylinder", (0.1, 0.5)))
    assert np.allclose(v.min(0), [-0.1, -0.1, -0.25], atol=1e-3) and np.allclose(
        v.max(0), [0.1, 0.1, 0.25], atol=1e-3
    )
    v, _ = meshes.part_triangles(Part("box", (1.0, 2.0, 3.0)))
    assert np.allclose(v.max(0), [0.5, 1.0, 1.5])
    v, _ = meshes.part_triangles(Part("sphere", (0.2,)))
    assert np.allclose(np.linalg.norm(v, axis=1), 0.2)


def test_objects_base_and_variation():
    rng = np.random.default_rng(0)
    from vista_mani.envs.scenes.assets.objects import build_target

    for cat in TARGET_CATEGORIES:
        heights = set()
        for size in ("small", "large"):
            parts, attrs = build_target(cat, rng, size=size)
            lo, hi = meshes.instance_local_bounds(
                Instance("x", "target", cat, (0, 0, 0), 0.0, parts)
            )
            assert abs(lo[2]) < 1e-6 and abs(lo[0] + hi[0]) < 1e-6 and abs(lo[1] + hi[1]) < 1e-6
            heights.add(round(float(hi[2]), 3))
        assert len(heights) == 2, cat


def test_part_visual_file(tmp_path, monkeypatch):
    monkeypatch.setenv("VISTA_MANI_CACHE", str(tmp_path))
    assert meshes.part_visual_file(Part("box", (1, 1, 1))) is None
    tex = Part("box", (3.0, 4.0, 0.02), texture="wood", color=(0.6, 0.4, 0.3, 1.0))
    p1 = meshes.part_visual_file(tex)
    assert p1 and p1.endswith(".obj") and meshes.part_visual_file(tex) == p1
    text = open(p1).read()
    assert "mtllib" in text and "vt " in text
    mtl = open(p1[:-4] + ".mtl").read()
    assert "map_Kd" in mtl
    png = tmp_path / mtl.split("map_Kd ")[1].strip()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    p2 = meshes.part_visual_file(Part("mesh", (0.1, 0.1, 0.3), mesh="lathe:vase_bulb"))
    assert p2 != p1 and "Kd" in open(p2[:-4] + ".mtl").read()
    # the .obj carries the already-scaled geometry
    vs = np.array([list(map(float, ln.split()[1:4])) for ln in open(p2) if ln.startswith("v ")])
    assert np.allclose(vs.max(0)[2], 0.3, atol=1e-4)


def test_textures():
    for name in textures.TEXTURES:
        a = textures.texture_image(name, (0.8, 0.6, 0.4), size=64, seed=1)
        b = textures.texture_image(name, (0.8, 0.6, 0.4), size=64, seed=1)
        assert a.shape == (64, 64, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
        assert a.std() > 0.5


def test_support_surfaces_exist():
    s = generate_scene("train_001")
    for inst in s.instances:
        if inst.kind == "furniture" and inst.category in fur.SUPPORT_TYPES:
            srfs = fur.support_surfaces(inst)
            assert srfs and srfs[0].clearance == math.inf, inst.id
