"""``magic inspect``: the quality sheet of one design.

For a design it writes, under the output folder: ``renders.png`` (overview and onboard view at the reset
of each task), ``sheet.json`` and ``sheet.md`` with

- reachability: the fraction of points of the reach workspace (gripper pointing down) that reset-time
  IK brings the ee to within 1 cm and 10°;
- per task: the scripted expert's success rate and failure reasons over seeded episodes;
- per task: the occlusion rate — how much of the task's target the onboard camera does *not* see
  because of the robot itself, averaged over the expert's episodes. Each step renders the onboard
  camera's segmentation twice, with and without the robot's geoms (visual group 1), and compares the
  target's pixels (reach: the goal marker; pick, place: the cube; close: the goal cabinet's door).
"""

from __future__ import annotations

import collections
import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import gymnasium as gym
import imageio.v2 as imageio
import mujoco
import numpy as np
import tyro
from tqdm import tqdm

from morphgym import constants as C
from morphgym.collect import parse_morph
from morphgym.episode import EpisodeResult, rollout
from morphgym.experts import Expert, make_expert
from morphgym.mjcf import ROBOT_GEOM_GROUP, TASKS
from morphgym.morphology import Morphology
from morphgym.registration import ENV_IDS
from morphgym.rendering import side_by_side
from morphgym.spatial import QUAT_DOWN, quat_angle
from morphgym.tasks.reach import ANGLE_TOLERANCE

if TYPE_CHECKING:
    from morphgym.env import MorphEnv


@dataclasses.dataclass(frozen=True)
class InspectConfig:
    """Write the quality sheet of one design."""

    morph: Annotated[
        str, tyro.conf.arg(help="'human' or a JSON list/dict of link (and camera mount) deltas")
    ] = "human"
    out: Annotated[Path, tyro.conf.arg(help="output folder")] = Path("runs/inspect")
    episodes: Annotated[int, tyro.conf.arg(help="expert episodes per task")] = 10
    reach_points: Annotated[int, tyro.conf.arg(help="workspace points tested for reach")] = 60
    image_size: Annotated[int, tyro.conf.arg(help="onboard image side [px]")] = 96
    seed: Annotated[int, tyro.conf.arg(help="first episode seed")] = 0

    def __post_init__(self) -> None:
        if isinstance(parse_morph(self.morph), str):
            raise ValueError("inspect needs one design: 'human' or a JSON list/dict, not 'random'")
        if self.episodes < 1 or self.reach_points < 1:
            raise ValueError("episodes and reach_points must be >= 1")


class OcclusionMeter:
    """Visible fraction of a set of geoms or sites in the onboard view, with vs without the robot."""

    def __init__(self, model: mujoco.MjModel, size: int) -> None:
        self.renderer = mujoco.Renderer(model, size, size)
        self.renderer.enable_segmentation_rendering()
        self.without_robot = mujoco.MjvOption()
        self.without_robot.geomgroup[ROBOT_GEOM_GROUP] = 0

    def visible_fraction(
        self, data: mujoco.MjData, objtype: mujoco.mjtObj, ids: set[int]
    ) -> float | None:
        """Pixels of the target seen with the robot / pixels seen without it (None: out of view)."""
        counts = []
        for option in (None, self.without_robot):
            self.renderer.update_scene(data, camera="onboard", scene_option=option)
            seg = self.renderer.render()  # (H, W, 2): object id, object type
            mask = (seg[..., 1] == int(objtype)) & np.isin(seg[..., 0], list(ids))
            counts.append(int(mask.sum()))
        return None if counts[1] == 0 else min(1.0, counts[0] / counts[1])

    def close(self) -> None:
        self.renderer.close()


def _target(env: Any, task: str) -> tuple[mujoco.mjtObj, set[int]]:
    model = env.model
    if task == "reach":
        return mujoco.mjtObj.mjOBJ_SITE, {model.site("goal").id, model.site("goal_axis").id}
    if task == "close":
        name = C.CABINET_NAMES[env.task.cabinet]
        return mujoco.mjtObj.mjOBJ_GEOM, {model.geom(f"door_{name}").id}
    return mujoco.mjtObj.mjOBJ_GEOM, {model.geom("object").id}


def _episode(
    env: gym.Env,
    expert: Expert,
    meter: OcclusionMeter,
    seed: int,
    visible: list[float],
    tiles: list[np.ndarray] | None,
) -> EpisodeResult:
    """The expert's episode ``seed``: the target's visible fraction before each step onto
    ``visible`` (where in view), and with ``tiles`` the reset's half-size overview | onboard."""
    u = cast("MorphEnv", env.unwrapped)

    def tile(obs: dict[str, Any], info: dict[str, Any]) -> None:
        overview = env.render()
        assert isinstance(overview, np.ndarray)  # render_mode="rgb_array"
        assert tiles is not None  # tile is the on_reset only with tiles
        tiles.append(side_by_side(overview, obs["image"])[::2, ::2])  # half size

    def act(obs: dict[str, Any]) -> np.ndarray:
        # the target of this episode's reset (close: the cabinet it chose), in the state acted on
        fraction = meter.visible_fraction(u.data, *_target(u, u.task_name))
        if fraction is not None:
            visible.append(fraction)
        return expert.act(obs)

    return rollout(env, act, seed, expert=expert, on_reset=None if tiles is None else tile)


def reachability(morph: Morphology, points: int, seed: int) -> float:
    """Fraction of reach-workspace points (gripper down) that reset-time IK reaches."""
    env = cast(
        "MorphEnv",
        gym.make(
            ENV_IDS["reach"], morph=morph, image_size=16, camera_design=not morph.default_camera
        ).unwrapped,
    )
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    reached = 0
    for _ in range(points):
        target = np.array(
            [
                rng.uniform(*C.REACH_GOAL_X),
                rng.uniform(*C.REACH_GOAL_Y),
                rng.uniform(*C.REACH_GOAL_Z),
            ]
        )
        env.writer.place_arm(target, QUAT_DOWN, home="down")
        env.forward()
        pos, quat = env.scene.ee_pos(env.data), env.scene.ee_quat(env.data)
        reached += bool(
            np.linalg.norm(pos - target) < 0.01 and quat_angle(quat, QUAT_DOWN) < ANGLE_TOLERANCE
        )
    env.close()
    return reached / points


def camera_pose(morph: Morphology) -> dict[str, Any]:
    """The onboard camera's mount: its offset from the head's centre [m] (x forward, z up), its
    pitch below horizontal [deg], its field of view [deg], and the deltas from today's mount."""
    forward, side, up = C.CAMERA_OFFSET
    return {
        "offset_m": [forward + morph.camera_forward, side, up + morph.camera_height],
        "pitch_deg": float(np.degrees(C.CAMERA_PITCH + morph.camera_pitch)),
        "fovy_deg": C.CAMERA_FOVY,
        "deltas": {k: getattr(morph, k) for k in C.CAMERA_PARAMS},
    }


def inspect(cfg: InspectConfig) -> dict[str, Any]:
    """Builds the sheet; returns what ``sheet.json`` holds."""
    morph = parse_morph(cfg.morph)
    assert isinstance(morph, Morphology)
    cfg.out.mkdir(parents=True, exist_ok=True)
    sheet: dict[str, Any] = {"morph": morph.to_dict(), "lengths": morph.lengths(), "tasks": {}}
    sheet["camera"] = camera_pose(morph)
    camera_design = not morph.default_camera  # a moved camera is in the design (MorphEnv)
    tiles: list[np.ndarray] = []
    bar = tqdm(total=len(TASKS) * cfg.episodes, desc="inspect", unit="episode")
    for task in TASKS:
        env = gym.make(
            ENV_IDS[task],
            morph=morph,
            image_size=cfg.image_size,
            render_mode="rgb_array",
            camera_design=camera_design,
        )
        expert = make_expert(env)
        u = cast("MorphEnv", env.unwrapped)
        meter = OcclusionMeter(u.model, cfg.image_size)
        outcomes: collections.Counter[str] = collections.Counter()
        visible: list[float] = []
        for k in range(cfg.episodes):
            result = _episode(env, expert, meter, cfg.seed + k, visible, tiles if k == 0 else None)
            outcomes["success" if result.success else (expert.result.failure or "timeout")] += 1
            bar.update()
        meter.close()
        env.close()
        sheet["tasks"][task] = {
            "expert_success": outcomes["success"] / cfg.episodes,
            "failures": {k: v for k, v in outcomes.items() if k != "success"},
            "occlusion_rate": float(1.0 - np.mean(visible)) if visible else None,
        }
    bar.close()
    sheet["reachability"] = reachability(morph, cfg.reach_points, cfg.seed)
    imageio.imwrite(cfg.out / "renders.png", np.concatenate(tiles, axis=0))
    (cfg.out / "sheet.json").write_text(json.dumps(sheet, indent=2))
    (cfg.out / "sheet.md").write_text(_markdown(sheet, cfg))
    print(f"inspect: wrote the sheet of {morph.to_dict()} to {cfg.out.resolve()}")
    return sheet


def _markdown(sheet: dict[str, Any], cfg: InspectConfig) -> str:
    lines = ["# Design quality sheet", "", "| link | delta [m] | length [m] |", "|---|---|---|"]
    lines += [
        f"| {k} | {sheet['morph'][k]:+.3f} | {sheet['lengths'][k]:.3f} |" for k in sheet["morph"]
    ]
    cam = sheet["camera"]
    x, _, z = cam["offset_m"]
    lines += [
        "",
        f"Onboard camera: {x:.3f} m forward and {z:+.3f} m up from the head's centre, pitched "
        f"{cam['pitch_deg']:.1f}° down, {cam['fovy_deg']:g}° field of view"
        + ("" if all(v == 0 for v in cam["deltas"].values()) else " (moved from today's mount)"),
    ]
    lines += [
        "",
        f"Reachability of the reach workspace (gripper down, {cfg.reach_points} points): "
        f"**{sheet['reachability']:.0%}**",
        "",
        f"| task | expert success ({cfg.episodes} episodes) | failures | occlusion rate |",
        "|---|---|---|---|",
    ]
    for task, row in sheet["tasks"].items():
        occ = "—" if row["occlusion_rate"] is None else f"{row['occlusion_rate']:.0%}"
        lines.append(f"| {task} | {row['expert_success']:.0%} | {row['failures'] or '—'} | {occ} |")
    lines += [
        "",
        "Occlusion rate: the share of the task target's pixels (reach: goal marker; pick, "
        "place: cube; close: door) that the robot's own body hides from the onboard camera, "
        "averaged over the expert's steps.",
        "",
        "![overview and onboard view at the reset of reach, pick, place, close](renders.png)",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    inspect(tyro.cli(InspectConfig, args=argv, prog="magic inspect"))
    return 0
