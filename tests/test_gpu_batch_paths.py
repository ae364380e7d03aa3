"""The GPU path (``num_envs > 1`` sub-scenes) on this CPU machine, through stand-ins: tensors that
refuse numpy like CUDA tensors do (:class:`FakeCuda`), a batched corridor with the vista-mani envs'
reset rules (:class:`CorridorBatch`), ManiSkill's own GPU ``qpos`` setter over a host buffer.

Each test fails on the code the review found: full-batch joint writes on a partial reset, one
sync per env in ``evaluate``, per-slot partial resets into other apartments, CUDA tensors handed
to numpy, a one-seed list on a partial reset, and a whole-batch host copy per slot."""

from __future__ import annotations

import dataclasses
import math
from types import MethodType, SimpleNamespace

import batch_policies as BP
import fake_nav as FN
import numpy as np
import pytest
import torch

from vista_mani.envs import conventions as conv
from vista_mani.envs.actions import STOP, AgentPose
from vista_mani.envs.observation import NAV_CAMERA, policy_observation
from vista_mani.eval.run import batch, prepare
from vista_mani.eval.run.config import episode_seed
from vista_mani.eval.run.loop import EpisodeRunner
from vista_mani.eval.run.pool import run_in_process
from vista_mani.eval.run.trajectory import Trajectory


class Meter:
    """Elements copied device -> host."""

    def __init__(self) -> None:
        self.copied = 0


class FakeCuda:
    """A CUDA tensor as the host sees it: numpy refuses it (``np.asarray``, ``.numpy()``), ``.cpu()``
    copies it (counted in ``meter``); indexing and arithmetic stay on the "device"."""

    def __init__(self, t: torch.Tensor, meter: Meter) -> None:
        self.t, self.meter = t, meter

    shape = property(lambda self: self.t.shape)
    dtype = property(lambda self: self.t.dtype)
    ndim = property(lambda self: self.t.ndim)

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, k):
        return FakeCuda(self.t[k], self.meter)

    def __truediv__(self, other):
        return FakeCuda(self.t / other, self.meter)

    def float(self):
        return FakeCuda(self.t.float(), self.meter)

    def detach(self):
        return self

    def cpu(self) -> torch.Tensor:
        self.meter.copied += self.t.numel()
        return self.t.clone()

    def numpy(self):
        raise TypeError("can't convert cuda:0 device type tensor to numpy. Use Tensor.cpu()")

    def __array__(self, *args, **kwargs):
        return self.numpy()


def _stack(values, meter: Meter | None):
    t = torch.as_tensor(np.stack([np.asarray(v) for v in values]))
    return t if meter is None else FakeCuda(t, meter)


class CorridorBatch:
    """``num_envs`` fake corridors (tests/fake_nav.py) behind a vista-mani env's batched interface:
    ManiSkill's observation layout, ``reset(seed=..., options={"episode": [...], "env_idx": ...})``
    with the real env's rules (seeds: :func:`conv.check_seed`; a partial reset keeps each sub-env's
    apartment: :func:`conv.check_partial_scenes`; the construction's scenes are none of the
    split's), ``episode_states[i].stopped`` holds a sub-env still. ``meter``: FakeCuda tensors."""

    def __init__(self, n: int, meter: Meter | None = None) -> None:
        self.num_envs, self.meter = n, meter
        self.subs = [FN.FakeNav(privileged=True) for _ in range(n)]
        self.scenes = ["construction"] * n
        self.episode_states = [
            SimpleNamespace(stopped=False, action_success=True) for _ in self.subs
        ]
        self.last: list = [None] * n
        self.resets: list[tuple] = []
        self.produced = 0
        """Elements of the tensors returned (what one host copy of everything copies)."""

    @property
    def unwrapped(self):
        return self

    def reset(self, seed=None, options=None):
        options = dict(options or {})
        n = self.num_envs
        conv.check_seed(seed, n)
        idx = conv.reset_indices(options.get("env_idx"), n)
        ep = options["episode"]
        eps = list(ep) if isinstance(ep, (list, tuple)) else [ep]
        if sorted(idx) != list(range(n)):
            conv.check_partial_scenes(eps, idx, self.scenes)
        else:
            self.scenes = [e["scene"] for e in eps]
        self.resets.append((seed, idx, [e["id"] for e in eps]))
        states = list(self.episode_states)
        for i, e in zip(idx, eps, strict=True):
            self.last[i] = self.subs[i].reset(options={"episode": e})
            states[i] = SimpleNamespace(stopped=False, action_success=True)
        self.episode_states = states
        return self._batch()

    def step(self, action):
        acts = torch.as_tensor(action).reshape(-1).tolist()
        assert len(acts) == self.num_envs
        for i, (s, a) in enumerate(zip(self.episode_states, acts, strict=True)):
            if s.stopped:
                s.action_success = False
                continue
            obs, _, _, _, info = self.subs[i].step(a)
            self.last[i] = (obs, info)
            s.stopped, s.action_success = a == STOP, bool(info["action_success"])
        obs, info = self._batch()
        return obs, None, None, None, info

    def _batch(self):
        m = self.meter
        obs = [o for o, _ in self.last]
        infos = [i for _, i in self.last]
        out_obs = {
            "sensor_data": {
                NAV_CAMERA: {
                    "rgb": _stack([o["rgb"] for o in obs], m),
                    "depth": _stack(
                        [np.round(o["depth"] * 1000).astype(np.int16)[..., None] for o in obs], m
                    ),
                }
            },
            "sensor_param": {
                NAV_CAMERA: {"intrinsic_cv": _stack([o["intrinsics"] for o in obs], m)}
            },
            "extra": {
                "horizon": _stack([np.float32(o["horizon"]) for o in obs], m),
                "camera_pose": _stack([o["camera_pose"].reshape(16) for o in obs], m),
                "agent_pose": _stack([o["agent_pose"] for o in obs], m),
                "oracle_action": _stack([o["oracle_action"] for o in obs], m),
            },
        }
        out_info = {k: _stack([np.asarray(i[k]) for i in infos], m) for k in infos[0]}
        for v in [*_leaves(out_obs), *out_info.values()]:
            self.produced += v.t.numel() if isinstance(v, FakeCuda) else v.numel()
        return out_obs, out_info

    def close(self) -> None:
        pass


def _leaves(d):
    for v in d.values():
        yield from _leaves(v) if isinstance(v, dict) else [v]


def _records(fn):
    out: list = []
    fn(out.append)
    return sorted(
        ({k: v for k, v in r.to_json().items() if k != "wall_time_s"} for r in out),
        key=lambda r: r["episode_index"],
    )


# --------------------------------------------------------------------------- the batch driver


@pytest.mark.parametrize("agent", ["oracle", BP.spec("BatchedWalker")])
def test_shared_env_waves_give_the_unbatched_records(tmp_path, monkeypatch, agent):
    """7 episodes in 2 scenes on 3 GPU sub-envs: 3 full resets (waves), each with one seed per
    sub-env; every episode's record is its unbatched one; one host copy per reset and step."""
    eps = FN.episodes(n=7)
    plan = prepare(FN.config(tmp_path / "plan", agent=agent), episode_set=eps)
    setup, jobs = plan.setup, list(enumerate(plan.selected))

    def alone(on_record):
        runner = EpisodeRunner(setup, env=CorridorBatch(1))
        for index, ep in jobs:
            on_record(runner.run_episode_safe(ep, index))

    ref = _records(alone)
    assert all(r["termination"] == "stop" for r in ref), [r["error"] for r in ref]
    meter, shared = Meter(), {}

    def pick(s, n):
        shared["env"] = CorridorBatch(n, meter)
        return batch.SharedEnv(s, n, env=shared["env"])

    monkeypatch.setattr(batch, "pick_envs", pick)
    got = _records(lambda on: run_in_process(dataclasses.replace(setup, batch_size=3), jobs, on))
    assert got == ref
    env = shared["env"]
    assert [r[1] for r in env.resets] == [[0, 1, 2]] * 3  # full resets only, one per wave
    assert [r[2] for r in env.resets] == [
        ["ep0", "ep2", "ep4"],
        ["ep6", "ep1", "ep3"],
        ["ep5", "ep5", "ep5"],  # the last wave's free sub-envs replay its first episode
    ]
    for seeds, _, ids in env.resets:
        assert seeds == [episode_seed(setup.base_seed, i) for i in ids]
    assert meter.copied == env.produced  # every tensor came to the host exactly once


def test_a_failed_wave_reset_fails_its_episodes_only(tmp_path, monkeypatch):
    eps = FN.episodes(n=4)
    plan = prepare(FN.config(tmp_path / "plan"), episode_set=eps)
    setup, jobs = plan.setup, list(enumerate(plan.selected))
    calls = []

    class Flaky(CorridorBatch):
        def reset(self, seed=None, options=None):
            calls.append(1)
            if len(calls) == 1:
                raise RuntimeError("simulated GPU reset failure")
            return super().reset(seed, options)

    monkeypatch.setattr(batch, "pick_envs", lambda s, n: batch.SharedEnv(s, n, env=Flaky(n)))
    got = _records(lambda on: run_in_process(dataclasses.replace(setup, batch_size=2), jobs, on))
    bad = [r["episode_id"] for r in got if r["termination"] == "error"]
    assert bad == ["ep0", "ep2"]  # the first wave (scene0)
    assert all("simulated GPU reset failure" in r["error"] for r in got if r["error"])
    assert [r["termination"] for r in got if r["episode_id"] in ("ep1", "ep3")] == ["stop"] * 2


def test_cpu_slots_begin_at_once_without_waves(tmp_path, fake_nav):
    """OwnEnvs: a freed slot takes the next job while the others still run."""
    eps = fake_nav.episodes(n=3)
    plan = prepare(fake_nav.config(tmp_path / "plan"), episode_set=eps)
    driver = batch.BatchDriver(plan.setup, 2)
    try:
        assert driver.envs.waves is False
        jobs = list(enumerate(plan.selected))
        driver.start(jobs[0])
        driver.start(jobs[1])
        while not driver.round():
            pass
        assert driver.free_slot() is not None and not driver.idle()
    finally:
        driver.close()


# --------------------------------------------------------------------------- host copies


def test_trajectory_reads_device_tensors():
    meter = Meter()
    info = {
        "agent_pose": FakeCuda(torch.tensor([1.0, 2.0, 0.0, 90.0, 30.0]), meter),
        "distance_to_goal": FakeCuda(torch.tensor([1.5]), meter),
        "horizontal_distance": FakeCuda(torch.tensor([0.5]), meter),
        "target_in_view": FakeCuda(torch.tensor([True]), meter),
    }
    t = Trajectory()
    t.observe(info)
    assert t.poses == [[1.0, 2.0, 0.0, 90.0, 30.0]] and t.geodesic == [1.5]
    assert t.target_ever_seen is True


def test_policy_observation_copies_only_its_slot():
    """Each slot's conversion copies its own row, not the whole batch (bit-identical values)."""
    env = CorridorBatch(4, Meter())
    env.reset(seed=list(range(4)), options={"episode": FN.episodes(n=4).episodes})
    obs, _ = env._batch()
    env.meter.copied = 0
    total = sum(v.t.numel() for v in _leaves(obs))
    host = batch.to_host(obs)
    for i in range(4):
        got = policy_observation(obs, i)
        want = policy_observation(host, i)
        assert got.keys() == want.keys()
        for k in got:
            assert (
                np.array_equal(got[k], want[k])
                and np.asarray(got[k]).dtype == np.asarray(want[k]).dtype
            ), k
    assert env.meter.copied == 2 * total  # to_host once + 4 slots of a quarter each


# --------------------------------------------------------------------------- seeds


def test_seed_lists_are_per_sub_env():
    eps = [{"id": f"e{k}", "scene": "a"} for k in range(50)]
    one = conv.draw_episodes(eps, 5, [0, 1, 2], 7919)
    assert conv.draw_episodes(eps, [5], [0, 2], 7919) == [one[0], one[2]]  # a 1-list: one seed
    per = conv.draw_episodes(eps, [5, 6, 7], [2], 7919, num_envs=3)
    assert per == conv.draw_episodes(eps, 7, [2], 7919)  # sub-env 2 takes seed[2]
    with pytest.raises(ValueError, match="seed has 2 values for num_envs=3") as e:
        conv.draw_episodes(eps, [5, 6], [1], 7919, num_envs=3)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="none for sub-env 2"):
        conv.draw_episodes(eps, [5, 6], [2], 7919)
    conv.check_seed([1, 2, 3, 4], 4)
    conv.check_seed(None, 4)


# --------------------------------------------------------------------------- the env on GPU


class _GpuRobot:
    """ManiSkill's ``Articulation.qpos`` / ``qvel`` setters as on the GPU sim (their own code), over a
    host buffer: they write the rows of ``scene._reset_mask``, in sub-env order."""

    def __init__(self, scene, n: int) -> None:
        from mani_skill.utils.structs.articulation import Articulation

        self.scene, self.px, self.device, self.max_dof = scene, scene.px, torch.device("cpu"), 4
        self._scene_idxs = self._data_index = torch.arange(n)
        self._setters = (Articulation.qpos.fset, Articulation.qvel.fset)

    def set_qpos(self, q):
        self._setters[0](self, q)

    def set_qvel(self, q):
        self._setters[1](self, q)


def _gpu_env(n: int):
    from vista_mani.envs.tasks.object_nav import VistaObjectNavEnv as E

    qpos, qvel = torch.zeros(n, 4), torch.zeros(n, 4)
    px = SimpleNamespace(
        cuda_articulation_qpos=SimpleNamespace(torch=lambda: qpos),
        cuda_articulation_qvel=SimpleNamespace(torch=lambda: qvel),
        gpu_update_articulation_kinematics=lambda: None,
    )
    scene = SimpleNamespace(
        gpu_sim_enabled=True,
        px=px,
        _reset_mask=torch.ones(n, dtype=torch.bool),
        _gpu_apply_all=lambda: None,
        _gpu_fetch_all=lambda: None,
    )
    env = SimpleNamespace(num_envs=n, device=torch.device("cpu"), gpu_sim_enabled=True, scene=scene)
    env.agent = SimpleNamespace(robot=_GpuRobot(scene, n))
    env._teleport = MethodType(E._teleport, env)
    return env, qpos


def test_partial_reset_writes_only_the_reset_rows(monkeypatch):
    """ManiSkill resets sub-envs [2, 0] (reset mask rows 0 and 2): the joints of those two get
    their new start poses in sub-env order, the others keep theirs."""
    from vista_mani.envs.tasks import object_nav as ON

    n = 4
    env, qpos = _gpu_env(n)
    old = [AgentPose(float(i), 0.0, 0, 0) for i in range(n)]
    env._states = [SimpleNamespace(pose=p) for p in old]
    env._followers = [None] * n
    env._scenes = [SimpleNamespace(to_json=dict)] * n
    env.discrete = True
    env.preset = SimpleNamespace(
        agent_radius=0.18, camera_height=0.88, step_size=0.25, rotate_deg=30, look_deg=30
    )
    env.STATE_CLASS = lambda ep, scene, geom, preset: SimpleNamespace(pose=ep["pose"])
    monkeypatch.setattr(ON, "scene_geometry", lambda *a: None)
    monkeypatch.setattr(ON, "ShortestPathFollower", lambda *a, **k: SimpleNamespace(reset=list))
    new = {0: AgentPose(5.0, 1.0, 90, 30), 2: AgentPose(7.0, 2.0, 180, -30)}
    env._pending = {i: {"pose": p} for i, p in new.items()}
    env.scene._reset_mask = torch.tensor([True, False, True, False])
    qpos[:] = -1.0
    ON.VistaObjectNavEnv._initialize_episode(env, torch.tensor([2, 0]), {})
    for i in range(n):
        p = new.get(i)
        want = [-1.0] * 4 if p is None else [p.x, p.y, math.radians(p.yaw), math.radians(p.horizon)]
        assert qpos[i].tolist() == pytest.approx(want), i
    assert env._states[1].pose == old[1] and env._states[2].pose == new[2]


def test_evaluate_counts_target_pixels_in_one_copy(monkeypatch):
    """The target pixel counts of all sub-envs come to the host at once, not one ``.item()``
    sync per env; the values are the per-env counts."""
    from vista_mani.envs.tasks.object_nav import VistaObjectNavEnv as E

    n, h, w = 4, 6, 5
    g = torch.Generator().manual_seed(0)
    seg = torch.randint(0, 4, (n, h, w), generator=g, dtype=torch.int32)
    geom = SimpleNamespace(
        horizontal_distance=lambda t, x, y: 0.5,
        line_of_sight=lambda t, eye: True,
        lookup=lambda f, x, y: 1.25,
    )
    env = SimpleNamespace(device=torch.device("cpu"), min_target_pixels=8)
    env._states = [
        SimpleNamespace(
            target_index=i % 3,
            geom=geom,
            pose=AgentPose(0.0, 0.0, 0, 0),
            stopped=True,
            action_success=True,
            goal_field=None,
        )
        for i in range(n)
    ]
    env.preset = SimpleNamespace(success_distance=1.0, camera_height=0.88)
    env._render = lambda: {"segmentation": seg}
    for name in ("_target_mask", "_eye", "_info_tensors"):
        setattr(env, name, MethodType(getattr(E, name), env))
    syncs = []
    item = torch.Tensor.item
    monkeypatch.setattr(torch.Tensor, "item", lambda t: syncs.append(1) or item(t))
    info = E.evaluate(env)
    assert syncs == []
    want = [int((seg[i] == i % 3 + 1).sum()) for i in range(n)]
    assert info["target_pixels"].tolist() == want
    assert info["target_in_view"].tolist() == [c >= 8 for c in want]
    assert info["success"].tolist() == [c >= 8 for c in want]
