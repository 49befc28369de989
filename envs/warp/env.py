"""``BatchedMorphEnv``: N worlds of one task on MuJoCo Warp, every world its own design.

What runs where (docs/warp.md):

- **on the device** (warp: a GPU, or warp's CPU device for tests): the physics of every world (25
  substeps of 2 ms per env step), the commanded configuration's kinematics for the controller, and
  the onboard camera of every world (ray cast, no shadows);
- **batched on the host** (NumPy over worlds): the differential-IK step (:mod:`morphgym.warp.control`);
- **per world on the host**, through a C-MuJoCo shadow of each world (a :class:`~morphgym.MorphEnv`
  whose state is copied from the device after every step): the reset (the same seeded start as
  ``MorphEnv.reset``, so world ``i`` reset with seed ``s + i`` starts where ``MorphEnv`` does with
  seed ``s + i``), the task's success rule, the privileged state and the scripted experts — the
  C backend's own code, not a re-implementation. This shadow is the host-side cost per world-step
  that bounds the throughput on a GPU (``bench/gpu_check.sh`` measures it).

The API is Gymnasium's ``VectorEnv`` (autoreset on the next step, gymnasium's default): ``reset``
returns the batched observation dict (``image`` (N, S, S, 3) uint8, ``goal``, ``task``, ``morph``,
``privileged`` entries with a leading N), ``step`` takes (N, 8) actions. With ``camera_design`` the
onboard camera's mount is part of every world's design, as ``MorphEnv``'s (each world renders from
its own mount).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.collect import WARP_RENDERER as RENDERER  # the datasets' name of this renderer
from morphgym.env import ACTION_HIGH, ACTION_LOW, MorphEnv
from morphgym.errors import ActionError, EnvConfigError
from morphgym.mjcf import _check_task
from morphgym.morphology import DESIGN_VARIABLES, MorphLike, Morphology
from morphgym.warp._import import mjw, wp
from morphgym.warp.control import BatchedIK
from morphgym.warp.model import DesignBatch

_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
CONTACTS_PER_WORLD = 64  # contact slots per world on the device (the scene makes < 30)
CONSTRAINTS_PER_WORLD = 512  # constraint rows per world (elliptic cones: ~4 per contact)


def _host(array: Any) -> np.ndarray:
    """A host copy of a device array. On warp's CPU device ``numpy()`` is a view of the device
    memory, so writing into it would write into the simulation (as it did into qpos, moving the
    arm to its command, until 2026-12-21); on a GPU it is a copy already."""
    return np.array(array.numpy())


def quat_mul_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) Hamilton products a ⊗ b, wxyz."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def shorten_batch(q: np.ndarray, max_angle: float) -> np.ndarray:
    """(N, 4) unit quaternions with rotations above ``max_angle`` shortened to it (the shorter way)."""
    q = np.where(q[:, :1] < 0, -q, q)
    angle = 2.0 * np.arccos(np.clip(q[:, 0], -1.0, 1.0))
    axis = q[:, 1:] / np.maximum(np.linalg.norm(q[:, 1:], axis=1, keepdims=True), 1e-12)
    half = np.minimum(angle, max_angle)[:, None] / 2.0
    short = np.concatenate([np.cos(half), np.sin(half) * axis], axis=1)
    return np.where((angle > max_angle)[:, None], short, q)


@wp.kernel
def _to_uint8(rgb: wp.array3d(dtype=wp.vec3), image: wp.array4d(dtype=wp.uint8)):  # type: ignore[valid-type]
    """The renderer's colours in [0, 1] as uint8 pixels (rounded), on the device."""
    n, i, j = wp.tid()
    c = rgb[n, i, j]
    for k in range(3):
        image[n, i, j, k] = wp.uint8(wp.clamp(c[k], 0.0, 1.0) * 255.0 + 0.5)


class BatchedMorphEnv(gym.vector.VectorEnv):
    """``num_envs`` worlds of one task, each its own design, stepped together on MuJoCo Warp.

    Args:
        task: ``reach``, ``pick``, ``place`` or ``close``.
        num_envs: number of worlds.
        morph: every world's design: ``None`` (the human design), ``"random"`` (a new design drawn
            at every reset of a world, from that world's seeded generator), one design for all, or
            a sequence of ``num_envs`` designs (each a design or ``"random"``).
        camera_design: the onboard camera's mount is part of the design, as ``MorphEnv``'s:
            ``"random"`` draws it too, ``morph`` is (N, 10) (the links, then ``camera_forward,
            camera_height, camera_pitch``), and a design whose camera is not on today's mount
            needs it (refused without, with ``MorphEnv``'s error).
        image_size: side of the square onboard image [px], as ``MorphEnv``.
        device: warp device (``"cuda:0"``, ``"cpu"``); ``None`` is warp's default.
        rotation_action: ``"delta"`` or ``"target"``, as ``MorphEnv``.
        max_episode_steps: the time limit (200, the registered envs').
        autoreset: restart a world on the step after it ended (gymnasium's next-step autoreset);
            ``False`` leaves ended worlds as they are until :meth:`reset` (their steps are not
            counted and their results stay False), as a collection of one episode per world wants.
        device_images: ``obs["image"]`` is the device's own (N, S, S, 3) uint8 warp array, not a
            host copy: ``warp.to_torch(obs["image"])`` (or ``warp.to_jax``) shares it without a
            copy, so that a policy on the same GPU reads the images where they were rendered. The
            array is overwritten by the next step. The other entries are host arrays.
    """

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        task: str = "reach",
        num_envs: int = 8,
        morph: MorphLike | str | Sequence[MorphLike | str] | None = None,
        image_size: int = 64,
        device: str | None = None,
        rotation_action: str = "delta",
        max_episode_steps: int = C.MAX_EPISODE_STEPS,
        autoreset: bool = True,
        device_images: bool = False,
        camera_design: bool = False,
    ) -> None:
        self.task_name = _check_task(task)
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise EnvConfigError(f"num_envs must be a positive int, got {num_envs!r}")
        self.num_envs = int(num_envs)
        per_world = _per_world_designs(morph, self.num_envs)
        self.hosts = [
            MorphEnv(
                task,
                morph=m,
                image_size=image_size,
                rotation_action=rotation_action,
                camera_design=camera_design,
            )
            for m in per_world
        ]
        self.camera_design = camera_design
        host = self.hosts[0]
        self.image_size = host.image_size
        self.rotation_action = rotation_action
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset = autoreset
        self.device_images = device_images
        self.single_observation_space = host.observation_space
        self.single_action_space = host.action_space
        self.observation_space = gym.vector.utils.batch_space(host.observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(host.action_space, self.num_envs)
        self.device = device
        self.batch = DesignBatch(task, self.num_envs, device)
        scene = host.scene
        self._arm_qpos, self._arm_act = scene.arm_qpos, scene.arm_actuators
        self._finger_act, self._ee_site = scene.finger_actuators, scene.ee_site
        template = self.batch.template
        self._arm_jnt = np.array([template.joint(n).id for n in C.ARM_JOINT_NAMES])
        self.ik = BatchedIK(host.controller.arm_lower, host.controller.arm_upper)
        with wp.ScopedDevice(device):
            sizes = {"nconmax": CONTACTS_PER_WORLD, "njmax": CONSTRAINTS_PER_WORLD}
            self.data = mjw.make_data(template, nworld=self.num_envs, **sizes)
            self._cmd = mjw.make_data(template, nworld=self.num_envs, **sizes)
            self._render = mjw.create_render_context(
                template,
                nworld=self.num_envs,
                cam_res=(self.image_size, self.image_size),
                render_rgb=True,
                render_depth=False,
                cam_active=["onboard"],
                use_shadows=False,
                render_skybox=True,
            )
            side = (self.num_envs, self.image_size, self.image_size)
            self._rgb = wp.zeros(side, dtype=wp.vec3)
            self._image = wp.zeros((*side, 3), dtype=wp.uint8)
        self.q_cmd = np.zeros((self.num_envs, 7))
        self.elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._onehot = np.eye(4, dtype=np.float32)[host.task.index]

    # ------------------------------------------------------------------ device <-> host
    def _upload(self, worlds: np.ndarray) -> None:
        """Writes the host shadows' states of ``worlds`` into the device data."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[worlds] = True
        d = self.data
        with wp.ScopedDevice(self.device):
            mjw.reset_data(self.batch.model, d, reset=wp.array(mask, dtype=bool))
            state = {
                "qpos": _host(d.qpos),
                "qvel": _host(d.qvel),
                "ctrl": _host(d.ctrl),
                "mocap_pos": _host(d.mocap_pos),
                "mocap_quat": _host(d.mocap_quat),
            }
            for w in worlds:
                for name, rows in state.items():
                    rows[w] = getattr(self.hosts[w].data, name)
            for name, rows in state.items():
                getattr(d, name).assign(rows)
            mjw.forward(self.batch.model, d)

    def _download(self) -> dict[str, np.ndarray]:
        d = self.data
        return {"qpos": _host(d.qpos), "qvel": _host(d.qvel)}

    def _sync_hosts(self, state: dict[str, np.ndarray], worlds: np.ndarray) -> None:
        """Copies the device state into the shadows of ``worlds`` and recomputes their kinematics
        and contacts (what the success rules, the privileged state and the experts read)."""
        for w in worlds:
            host = self.hosts[w]
            host.data.qpos[:] = state["qpos"][w]
            host.data.qvel[:] = state["qvel"][w]
            mujoco.mj_kinematics(host.model, host.data)
            mujoco.mj_collision(host.model, host.data)
            controller = host.controller
            controller.q_cmd = self.q_cmd[w].copy()
            controller.configuration.update(controller._ik_qpos(host.data.qpos, controller.q_cmd))

    def _command_kinematics(
        self, qpos: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """ee position, ee quaternion (wxyz), joint anchors and axes of every world's commanded
        arm; ``qpos``: a host copy of the device's qpos where the caller holds one."""
        qpos = (_host(self.data.qpos) if qpos is None else qpos).copy()
        qpos[:, self._arm_qpos] = self.q_cmd
        with wp.ScopedDevice(self.device):
            self._cmd.qpos.assign(qpos)
            mjw.kinematics(self.batch.model, self._cmd)
        ee = _host(self._cmd.site_xpos)[:, self._ee_site].astype(np.float64)
        quat = _host(self._cmd.site_xquat)[:, self._ee_site].astype(np.float64)
        anchors = _host(self._cmd.xanchor)[:, self._arm_jnt].astype(np.float64)
        axes = _host(self._cmd.xaxis)[:, self._arm_jnt].astype(np.float64)
        return ee, quat, anchors, axes

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Resets every world; world ``i`` with seed ``seed + i`` (or ``seed[i]``).
        ``options={"morph": ...}`` switches designs as ``MorphEnv``'s option (one for all)."""
        seeds = _world_seeds(seed, self.num_envs)
        worlds = np.arange(self.num_envs)
        self._reset_worlds(worlds, seeds, options)
        self._done[:] = False
        obs = self._observe(worlds)
        info = {"is_success": np.zeros(self.num_envs, dtype=bool), "morph": self.morphs()}
        return obs, info

    def _reset_worlds(
        self,
        worlds: np.ndarray,
        seeds: Sequence[int | None],
        options: dict[str, Any] | None = None,
    ) -> None:
        for w, s in zip(worlds, seeds, strict=True):
            self.hosts[w].reset_state(seed=s, options=options)
            self.q_cmd[w] = self.hosts[w].controller.q_cmd
        self.batch.set_designs(list(worlds), [self.hosts[w].morph for w in worlds])
        self._upload(worlds)
        self.elapsed[worlds] = 0

    def _actions(self, actions: Any) -> np.ndarray:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ActionError(f"actions must be ({self.num_envs}, 8) numbers") from None
        if a.shape != (self.num_envs, 8):
            raise ActionError(f"actions must have shape ({self.num_envs}, 8), got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = sorted({int(i) for i in np.argwhere(~np.isfinite(a))[:, 0]})
            raise ActionError(f"actions of worlds {bad} have NaN or inf entries")
        return np.clip(a, ACTION_LOW, ACTION_HIGH)

    def step(
        self, actions: Any
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = self._actions(actions)
        restart = np.flatnonzero(self._done) if self.autoreset else np.zeros(0, dtype=np.int64)
        if len(restart):  # autoreset (next step): these worlds restart and ignore their action
            self._reset_worlds(restart, [None] * len(restart))
        qpos = _host(self.data.qpos)  # one device read for the anchor and the lead bound
        ee, ee_quat, anchors, axes = self._command_kinematics(qpos)
        quat = a[:, 3:7]
        norm = np.linalg.norm(quat, axis=1, keepdims=True)
        quat = np.where(norm < 1e-8, _IDENTITY, quat / np.maximum(norm, 1e-8))
        if self.rotation_action == "target":
            turn = quat_mul_batch(quat, ee_quat * np.array([1.0, -1.0, -1.0, -1.0]))
            turn = shorten_batch(turn, self.hosts[0].target_turn)
            quat = np.where(norm < 1e-8, _IDENTITY, turn)
        quat = shorten_batch(quat, C.MAX_ROTATION_STEP)
        measured = qpos[:, self._arm_qpos].astype(np.float64)
        self.q_cmd = self.ik.step(self.q_cmd, measured, ee, ee_quat, anchors, axes, a[:, :3], quat)
        ctrl = _host(self.data.ctrl)
        ctrl[:, self._arm_act] = self.q_cmd
        ctrl[:, self._finger_act] = a[:, 7:8] * C.FINGER_MAX_OPENING
        with wp.ScopedDevice(self.device):
            self.data.ctrl.assign(ctrl)
            for _ in range(C.N_SUBSTEPS):
                mjw.step(self.batch.model, self.data)
            mjw.forward(self.batch.model, self.data)
        stepped = ~self._done  # the worlds whose episode this step continues
        if len(restart):  # they return their reset observation: the step is undone for them
            self.q_cmd[restart] = [self.hosts[w].controller.q_cmd for w in restart]
            self._upload(restart)
        state = self._download()
        unstable = stepped & ~(
            np.isfinite(state["qpos"]).all(axis=1) & np.isfinite(state["qvel"]).all(axis=1)
        )
        self._sync_hosts(state, np.flatnonzero(stepped & ~unstable))
        self.elapsed[stepped] += 1
        success = np.zeros(self.num_envs, dtype=bool)
        terms: list[dict[str, float]] = [{} for _ in range(self.num_envs)]
        for w in np.flatnonzero(stepped & ~unstable):
            host = self.hosts[w]
            success[w], terms[w] = host.task.update(host.scene, host.data)
        terminated = success.copy()
        truncated = stepped & (unstable | (self.elapsed >= self.max_episode_steps))
        # Autoreset: a world that ended restarts on its next step. Without: it stays ended.
        self._done = (
            (terminated | truncated) if self.autoreset else (self._done | terminated | truncated)
        )
        obs = self._observe(np.arange(self.num_envs))
        info = {
            "is_success": success,
            "sim_unstable": unstable,
            "terms": terms,
            "morph": self.morphs(),
        }
        return obs, success.astype(np.float64), terminated, truncated, info

    # ------------------------------------------------------------------ observation
    def render_onboard(self) -> Any:
        """(N, S, S, 3) uint8: every world's onboard image of the current device state; a NumPy
        copy, or with ``device_images`` the device array itself (reused by the next render)."""
        with wp.ScopedDevice(self.device):
            mjw.refit_bvh(self.batch.model, self.data, self._render)
            mjw.render(self.batch.model, self.data, self._render)
            mjw.get_rgb(self._render, 0, self._rgb)
            wp.launch(_to_uint8, dim=self._rgb.shape, inputs=[self._rgb], outputs=[self._image])
        return self._image if self.device_images else _host(self._image)

    def _observe(self, worlds: np.ndarray) -> dict[str, Any]:
        privileged = [self.hosts[w].privileged() for w in worlds]
        return {
            "image": self.render_onboard(),
            "goal": np.stack([self.hosts[w].task.goal_observation() for w in worlds]),
            "task": np.repeat(self._onehot[None], len(worlds), axis=0),
            "morph": np.stack([self.hosts[w]._morph_obs for w in worlds]),
            "privileged": {k: np.stack([p[k] for p in privileged]) for k in privileged[0]},
        }

    def morphs(self) -> np.ndarray:
        """Every world's current design as its ``morph`` observation holds it, float64: (N, 7) link
        deltas [m], with ``camera_design`` (N, 10), the camera mount's three after them."""
        return np.stack([h.design_vector for h in self.hosts])

    def close(self, **kwargs: Any) -> None:
        for host in self.hosts:
            host.close()


def _per_world_designs(
    morph: MorphLike | str | Sequence[MorphLike | str] | None, n: int
) -> list[Any]:
    if morph is None or isinstance(morph, (str, Morphology, dict)):
        return [morph] * n
    items = list(morph)
    if len(items) in (len(C.LINKS), len(DESIGN_VARIABLES)) and all(
        isinstance(v, (int, float, np.floating)) for v in items
    ):
        return [Morphology.from_any(items)] * n
    if len(items) != n:
        raise EnvConfigError(f"{len(items)} designs given for {n} worlds; give one or {n}")
    return items


def _world_seeds(seed: int | Sequence[int] | None, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds: list[int | None] = [int(s) for s in seed]
    if len(seeds) != n:
        raise EnvConfigError(f"{len(seeds)} seeds given for {n} worlds")
    return seeds


__all__ = ["RENDERER", "BatchedMorphEnv"]
