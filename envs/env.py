"""``MorphEnv``: the gymnasium environment shared by the four tasks."""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from morphgym import constants as C
from morphgym.controller import IKController
from morphgym.errors import ActionError, EnvConfigError
from morphgym.mjcf import TASKS, build_model
from morphgym.morphology import MorphLike, Morphology
from morphgym.rendering import CameraRenderer
from morphgym.scene import Scene
from morphgym.schema import PRIVILEGED_KEYS, PRIVILEGED_SIZES  # also importable from here
from morphgym.spatial import quat_conj, quat_mul, shorten_rotation
from morphgym.task_table import EXPERTS, TASK_CLASSES
from morphgym.workers import exit_with_parent
from morphgym.writer import SceneWriter

ACTION_LOW = np.array([-C.MAX_TRANSLATION_STEP] * 3 + [-1.0] * 4 + [0.0], dtype=np.float32)
ACTION_HIGH = np.array([C.MAX_TRANSLATION_STEP] * 3 + [1.0] * 4 + [1.0], dtype=np.float32)
IMAGE_SIZE_RANGE = (16, 1024)  # [px]
#: What the action's quaternion means: a turn of the commanded orientation (the paper) or a
#: world-frame target orientation (``MorphEnv.delta_action``).
ROTATION_ACTIONS: tuple[str, ...] = ("delta", "target")
_SETTLE_STEPS = 60  # physics steps after a reset so that contacts and the servos settle


def _unit(n: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)


class MorphEnv(gym.Env):
    """A robot of any morphology doing one of the paper's tasks, seen from its own head camera.

    Registered as ``MorphReach-v0``, ``MorphPick-v0``, ``MorphPlace-v0`` and ``MorphClose-v0``
    (200-step limit, 20 Hz control, 25 physics steps of 2 ms per env step).

    **Keyword arguments** of ``gymnasium.make``:

    - ``morph``: ``None`` (human-expert design), a :class:`~morphgym.Morphology`, 7 deltas in link
      order, a dict by link name, or ``"random"`` (a new design drawn at every reset from the env's
      seeded generator). ``reset(options={"morph": m})`` switches design for that and later resets.
    - ``image_size``: side of the square onboard image [px], 16–1024 (default 150, as the paper).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the external camera ``overview``, 480×640).
    - ``rotation_action``: ``"delta"`` (default, the paper) or ``"target"``: what the action's
      quaternion means (see **Action**).
    - ``camera_design``: ``False`` (default) or ``True``: the onboard camera's mount is part of the
      design (beyond the paper): ``"random"`` draws it too, ``morph`` is (10,) (the links, then
      ``camera_forward, camera_height, camera_pitch``), and a design whose camera is not on
      today's mount needs it (so that the observation says where the camera is).

    **Observation** (``Dict``): ``image`` uint8 (S, S, 3) from camera ``onboard``; ``goal`` (7,) the
    reach goal pose (xyz [m], quat wxyz), zeros for other tasks; ``task`` (4,) one-hot over ``reach,
    pick, place, close``; ``morph`` (7,) deltas [m] ((10,) with ``camera_design``); ``privileged``,
    a ``Dict`` of the simulator's ground truth: ``joints`` (8: arm joints [rad], gripper aperture
    [m]), ``ee`` (9: position, quat wxyz, two finger positions [m]), ``ee_goal`` (7: the task's
    target ee pose), ``object`` (7: position, quat wxyz), ``contact`` (2: finger–object contact
    flag, ee–object distance [m]), ``cabinet`` (2: door opening of the left and right cabinet [rad],
    0 closed), ``ee_cmd`` (7: the commanded ee pose that the next action displaces, xyz [m], quat
    wxyz; it leads the measured ``ee`` under load; dataset format 2, docs/dataset.md).

    **Action** (Box (8,)): ``dx, dy, dz`` ee displacement in the world frame, each within ±0.04 m;
    a delta-rotation quaternion ``qw, qx, qy, qz`` (normalised here, a zero vector is no rotation;
    rotations over 0.3 rad are shortened to 0.3 rad); finger command 0 (closed) … 1 (open).
    With ``rotation_action="target"`` the quaternion is instead the ee's target orientation in the
    world frame: each step the controller turns the commanded orientation towards it by at most the
    task expert's turn per step (``Expert.rotation_speed``, 0.15 rad; 0.08 for place), so an expert's
    waypoint orientation, given as the action, moves the arm as its delta does (to rounding)
    (:meth:`delta_action`). Beyond the paper, whose policy outputs a displacement (docs/robot.md).
    Finite values outside the bounds are clipped; NaN/inf or a wrong shape raise ``ActionError``.
    mink IK turns the target into joint position targets (see :mod:`morphgym.controller`).

    **Reward** 1.0 on success, else 0.0 (the paper learns from demonstrations, not rewards); the
    task's named terms are in ``info["terms"]``. **Termination**: success (``info["is_success"]``,
    set every step). **Truncation**: the 200-step limit (``TimeLimit``), or a simulation that went
    unstable (``info["sim_unstable"] = True``; the last finite observation is returned).

    **Version history**: v0 — initial release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(C.CONTROL_HZ)}

    def __init__(
        self,
        task: str = "reach",
        morph: MorphLike | str | None = None,
        image_size: int = 150,
        render_mode: str | None = None,
        rotation_action: str = "delta",
        camera_design: bool = False,
        **unknown: Any,
    ) -> None:
        if unknown:
            raise TypeError(
                f"unknown keyword argument(s) {sorted(unknown)}; MorphEnv takes "
                "morph, image_size, render_mode, rotation_action, camera_design"
            )
        if not isinstance(camera_design, bool):
            raise EnvConfigError(f"camera_design must be True or False, got {camera_design!r}")
        self.camera_design = camera_design
        if rotation_action not in ROTATION_ACTIONS:
            raise EnvConfigError(
                f"rotation_action {rotation_action!r} is not one of {list(ROTATION_ACTIONS)}"
            )
        if task not in TASKS:
            raise EnvConfigError(f"unknown task {task!r}; valid tasks are {list(TASKS)}")
        if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)):
            raise TypeError(f"image_size must be an int (pixels), got {image_size!r}")
        if not IMAGE_SIZE_RANGE[0] <= int(image_size) <= IMAGE_SIZE_RANGE[1]:
            raise EnvConfigError(
                f"image_size {image_size} is outside [{IMAGE_SIZE_RANGE[0]}, {IMAGE_SIZE_RANGE[1]}]"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise EnvConfigError(
                f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'"
            )
        _exit_with_parent_if_worker()
        self.task_name = task
        self.rotation_action = rotation_action
        # The target mode turns as fast as the task's expert.
        self.target_turn = EXPERTS[task].rotation_speed  # [rad per step]
        self.image_size = int(image_size)
        self.render_mode = render_mode
        self.random_morph = isinstance(morph, str) and morph == "random"
        if isinstance(morph, str) and not self.random_morph:
            raise EnvConfigError(
                f"morph {morph!r} is not a design; pass None, 'random', 7 deltas or a dict"
            )
        self.task = TASK_CLASSES[task]()
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8),
                "goal": _unit(7),
                "task": spaces.Box(0.0, 1.0, (len(TASKS),), np.float32),
                "morph": _unit(10 if camera_design else 7),
                "privileged": spaces.Dict({k: _unit(PRIVILEGED_SIZES[k]) for k in PRIVILEGED_KEYS}),
            }
        )
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._task_onehot = np.eye(len(TASKS), dtype=np.float32)[self.task.index]
        self.model: mujoco.MjModel | None = None
        self._onboard: CameraRenderer | None = None
        self._overview: CameraRenderer | None = None
        self._last_obs: dict[str, Any] | None = None
        initial = Morphology.human() if morph is None or self.random_morph else morph
        self._load(Morphology.from_any(initial))

    # ------------------------------------------------------------------ design switching
    def _load(self, morph: Morphology) -> None:
        """Makes ``morph`` the current design: compiled model (cached), data, IK, renderers."""
        self.morph = morph
        if not (self.camera_design or morph.default_camera):
            raise EnvConfigError(
                f"design {morph.design_dict()} moves the camera off today's mount: make the env "
                "with camera_design=True, so that its morph observation holds the mount"
            )
        self._morph_obs = self.design_vector.astype(np.float32)
        model = build_model(morph, self.task_name)
        if model is self.model:
            return
        self.model = model
        self.data = mujoco.MjData(model)
        self.scene = Scene(model)
        self.controller = IKController(model, dt=1.0 / C.CONTROL_HZ)
        self.writer = SceneWriter(model, self.data, self.scene, self.controller)
        # A design switch keeps the renderers' GL contexts (see morphgym.rendering).
        if self._onboard is None:
            self._onboard = CameraRenderer(model, self.image_size, self.image_size)
        else:
            self._onboard.set_model(model)
        if self._overview is not None:
            self._overview.set_model(model)
        self._warnings = self.data.warning.number.copy()

    @property
    def design_vector(self) -> np.ndarray:
        """The current design as the ``morph`` observation holds it, float64: the seven link
        deltas, and with ``camera_design`` the camera mount's three after them."""
        return self.morph.design_array() if self.camera_design else self.morph.to_array()

    def _close_renderers(self) -> None:
        for renderer in (self._onboard, self._overview):
            if renderer is not None:
                renderer.close()
        self._onboard = self._overview = None

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        info = self.reset_state(seed=seed, options=options)
        obs = self._observe()
        self._last_obs = obs
        return obs, info

    def reset_state(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """Everything :meth:`reset` does but the observation: the simulator state of a new
        episode, settled. Returns the reset's info. The warp backend resets its worlds this way
        (morphgym.warp) and renders them itself."""
        super().reset(seed=seed)
        options = dict(options or {})
        if "morph" in options:
            chosen = options.pop("morph")
            self.random_morph = isinstance(chosen, str) and chosen == "random"
            if not self.random_morph:
                self._load(Morphology.from_any(chosen))
        if options:
            raise EnvConfigError(f"unknown reset option(s) {sorted(options)}; valid: ['morph']")
        if self.random_morph:
            self._load(Morphology.sample(self.np_random, camera=self.camera_design))
        mujoco.mj_resetData(self.model, self.data)
        self.task.reset(self.writer, self.np_random)
        self.forward()
        self.controller.reset(self.data)
        self.data.ctrl[self.scene.arm_actuators] = self.controller.q_cmd
        mujoco.mj_step(self.model, self.data, nstep=_SETTLE_STEPS)
        mujoco.mj_forward(self.model, self.data)
        self._warnings = self.data.warning.number.copy()
        self.controller.reset(self.data)
        self.data.ctrl[self.scene.arm_actuators] = self.controller.q_cmd
        return {"is_success": False, "sim_unstable": False, "morph": self.design_vector}

    def _check_action(self, action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ActionError(f"action must be 8 numbers, got {action!r}") from None
        if a.shape != (8,):
            raise ActionError(
                f"action must have shape (8,) (dx, dy, dz, qw, qx, qy, qz, finger), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ActionError(f"action has NaN or inf entries: {a.tolist()}")
        return np.clip(a, ACTION_LOW, ACTION_HIGH)

    def delta_action(self, action: Any) -> np.ndarray:
        """The delta action (8,) float32 that a ``rotation_action="target"`` action means now: its
        quaternion, a world-frame target orientation, becomes the turn from the commanded orientation
        (the one the next step displaces) towards it, at most :attr:`target_turn`. A zero
        quaternion keeps the orientation. ``step`` applies this in the target mode; DAgger uses it
        to run a target-mode policy in a delta-mode env."""
        return self._turn_towards(self._check_action(action))

    def _turn_towards(self, a: np.ndarray) -> np.ndarray:
        """:meth:`delta_action` of an action already checked and clipped."""
        target = a[3:7]
        norm = float(np.linalg.norm(target))
        if norm < 1e-8:
            turn = np.array([1.0, 0.0, 0.0, 0.0])
        else:
            current = self.controller.anchor_ee_pose(self.data).rotation().wxyz
            turn = quat_mul(target / norm, quat_conj(current))
            turn = shorten_rotation(turn if turn[0] >= 0 else -turn, self.target_turn)
        return np.concatenate([a[:3], turn, a[7:]]).astype(np.float32)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = self._check_action(action)
        if self.rotation_action == "target":
            a = self._turn_towards(a).astype(np.float64)
        quat = a[3:7]
        norm = float(np.linalg.norm(quat))
        quat = np.array([1.0, 0.0, 0.0, 0.0]) if norm < 1e-8 else quat / norm
        quat = shorten_rotation(quat, C.MAX_ROTATION_STEP)
        q_cmd = self.controller.step(self.data, a[:3], quat)
        self.data.ctrl[self.scene.arm_actuators] = q_cmd
        self.data.ctrl[self.scene.finger_actuators] = a[7] * C.FINGER_MAX_OPENING
        mujoco.mj_step(self.model, self.data, nstep=C.N_SUBSTEPS)
        # mj_step leaves positions, contacts and sites at the start of its last substep; one forward
        # pass makes the image, the privileged state and the success check agree with qpos.
        mujoco.mj_forward(self.model, self.data)

        if self._unstable():
            info = {"is_success": False, "sim_unstable": True, "terms": {}}
            assert self._last_obs is not None
            return self._last_obs, 0.0, False, True, info
        success, terms = self.task.update(self.scene, self.data)
        obs = self._observe()
        self._last_obs = obs
        info = {"is_success": bool(success), "sim_unstable": False, "terms": terms}
        return obs, float(success), bool(success), False, info

    def _unstable(self) -> bool:
        counts = self.data.warning.number.copy()
        grew = bool(np.any(counts > self._warnings))
        self._warnings = counts
        return grew or not (
            np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))
        )

    def observe(self) -> dict[str, Any]:
        """The observation of the current simulator state, e.g. after a state was set by hand
        (``magic perturb`` renders expert-labelled states this way); ``step`` and ``reset``
        return the same dict."""
        return self._observe()

    def _observe(self) -> dict[str, Any]:
        assert self._onboard is not None
        self._onboard.update_scene(self.data, camera="onboard")
        image = self._onboard.render()
        return {
            "image": image,
            "goal": self.task.goal_observation(),
            "task": self._task_onehot.copy(),
            "morph": self._morph_obs.copy(),
            "privileged": self.privileged(),
        }

    def privileged(self) -> dict[str, np.ndarray]:
        """The simulator's ground truth, as in the observation's ``privileged`` dict."""
        s, d = self.scene, self.data
        fingers = d.qpos[s.finger_qpos]
        obj = s.object_pose(d)
        ee = s.ee_pos(d)
        anchor = self.controller.anchor_ee_pose(d)  # what the next action's displacement moves
        values = {
            "joints": np.concatenate([d.qpos[s.arm_qpos], [fingers.sum()]]),
            "ee": np.concatenate([ee, s.ee_quat(d), fingers]),
            "ee_goal": self.task.ee_goal(s, d),
            "object": obj,
            "contact": np.array([float(s.finger_contact(d)), float(np.linalg.norm(ee - obj[:3]))]),
            "cabinet": d.qpos[s.door_qpos],
            "ee_cmd": np.concatenate([anchor.translation(), anchor.rotation().wxyz]),
        }
        return {k: np.asarray(v, dtype=np.float32) for k, v in values.items()}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._overview is None:
            self._overview = CameraRenderer(self.model, *C.OVERVIEW_SIZE)
        self._overview.update_scene(self.data, camera="overview")
        return self._overview.render()

    def close(self) -> None:
        self._close_renderers()


@functools.cache
def _exit_with_parent_if_worker() -> None:
    """In a multiprocessing child (a worker of gymnasium's ``AsyncVectorEnv``, of SB3's
    ``SubprocVecEnv``, of any pool), makes this process exit when its parent does: a parent killed
    with SIGKILL (an out-of-memory kill, a stopped notebook kernel) would otherwise leave its env
    workers alive and idle. Once per process; the parent is the OS parent (a forkserver's children
    die with the forkserver, which dies with its own parent)."""
    if mp.parent_process() is not None:
        exit_with_parent(os.getppid())
