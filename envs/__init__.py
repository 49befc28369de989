"""morphgym: MuJoCo environments whose robot is generated from a morphology vector.

What lives here: the design (``morphology``, ``constants``) and its MJCF (``mjcf``); the env
(``env``: the Gymnasium API, observation and action; ``tasks``: each task's start and success;
``writer``: the start written into the simulator, the arm placed by IK; ``scene``: state readers;
``controller``: mink IK; ``rendering``); the task table (``task_table``), registration, vector envs
and wrappers; the scripted experts (``experts``); data (``collect``, ``dataset``, ``perturb``;
``schema``: the privileged state's table and the dataset format), the worker pool of every parallel
stage (``workers``) and the design inspection (``inspection``, ``demo``). It never imports torch.
"""

from __future__ import annotations

import os
import sys

# The GL backend must be chosen before mujoco is imported; EGL renders headless on Linux.
if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl"
# llvmpipe (Mesa's CPU renderer) without its rasteriser threads: they do not survive a fork, so a
# process that had rendered and then forked workers that render (gymnasium's
# AsyncVectorEnv(context="fork"), make_vec's "async" mode in a notebook) hung in them forever.
# Read when Mesa first loads; rendering is not slower without them (bench/bench_lp_threads.py).
if sys.platform.startswith("linux"):
    os.environ.setdefault("LP_NUM_THREADS", "0")

from morphgym.constants import BASE_LENGTHS, DELTA_RANGES, LINKS
from morphgym.env import ROTATION_ACTIONS, MorphEnv
from morphgym.errors import (
    ActionError,
    EnvConfigError,
    MorphgymError,
    MorphologyError,
)
from morphgym.experts import FAILURE_REASONS, Expert, make_expert
from morphgym.mjcf import TASKS, build_mjcf, build_model, mjcf_sha1
from morphgym.morphology import Morphology
from morphgym.registration import ENV_IDS, register_envs
from morphgym.rendering import side_by_side
from morphgym.task_table import TASK_TABLE, TaskSpec
from morphgym.vector import make_vec
from morphgym.workers import WorkerPool, WorkerPoolError
from morphgym.wrappers import FlatDictObservation

register_envs()

__all__ = [
    "BASE_LENGTHS",
    "DELTA_RANGES",
    "ENV_IDS",
    "FAILURE_REASONS",
    "LINKS",
    "ROTATION_ACTIONS",
    "TASKS",
    "TASK_TABLE",
    "ActionError",
    "EnvConfigError",
    "Expert",
    "FlatDictObservation",
    "MorphEnv",
    "MorphgymError",
    "Morphology",
    "MorphologyError",
    "TaskSpec",
    "WorkerPool",
    "WorkerPoolError",
    "build_mjcf",
    "build_model",
    "make_expert",
    "make_vec",
    "mjcf_sha1",
    "side_by_side",
]
