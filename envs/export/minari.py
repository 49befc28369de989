"""``magic export --format minari``: a morphgym dataset folder as a Minari dataset, written by
Minari's own ``create_dataset_from_buffers`` (Minari 0.5.4 needs no torch).

A Minari episode of T steps holds T + 1 observations: the one after the last action too. Dataset
format 3 records it (``obs_final``), and this export reads it; a format-2 folder is refused. The
two other ways cost more or lose data: replaying an episode from its seed with its executed
actions runs the IK and a render every step again, about what the collection cost, and is exact
only where the simulation is deterministic across machines and versions, so each replay would
have to be checked bit for bit against the recorded observations; dropping the last step drops
the step that succeeded. Recording one more observation costs one frame per episode when it is
collected, and is exact by construction.

The mapping follows the env's contract: ``observations`` are the env's observation dicts
(image, goal, task, morph, privileged), T + 1 of them; ``actions`` the actions the env executed
(``executed_actions`` where DART's differ from the label); ``rewards`` the env's, 1.0 on the step
that succeeded; ``terminations[-1]`` = success, ``truncations[-1]`` = not success. Images are
stored raw (``jpeg_encoding=False``: lossless). The env spec is the registered env's with the
data's image size and design, so ``recover_environment()`` makes the env the episodes came from and
``reset(seed=episode.seed)`` starts where the episode started (a ``magic collect`` folder). Where
the camera mount is part of the design (``magic collect --camera-design``: the shards'
``design_variables`` name ten entries), the spec adds ``camera_design=True``, the ``morph``
observation holds the ten, and each episode's metadata names them (``design_variables``) beside
its design (``morph``), as its shard does; a dataset of link designs gains no metadata.

The dataset is built under a hidden staging folder beside its place in ``MINARI_DATASETS_PATH``
and moved there when complete.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import h5py
import numpy as np
from tqdm import tqdm

from morphgym.constants import LINKS
from morphgym.dataset import episode_groups, read_observations
from morphgym.errors import ExportError
from morphgym.export.folders import check_design, design_names, source_shards, staged
from morphgym.morphology import Morphology

#: The dataset format that holds each episode's final observation.
FINAL_OBSERVATION_VERSION = 3


def episode_buffer(group: h5py.Group, episode: int) -> Any:
    """One episode (HDF5 group) as Minari's ``EpisodeBuffer`` with id ``episode``."""
    from minari.data_collector import EpisodeBuffer

    if "obs_final" not in group:
        raise ExportError(
            f"{group.file.filename}:{group.name} has no obs_final, the observation after its last "
            "action that a Minari episode needs; expert-perturbed episodes are no trajectories"
        )
    steps = int(group.attrs["num_steps"])
    success = bool(group.attrs["success"])
    last = np.arange(steps) == steps - 1
    executed = "executed_actions" if "executed_actions" in group else "actions"
    return EpisodeBuffer(
        id=episode,
        seed=int(group.attrs["seed"]),
        observations=read_observations(group, final=True),
        actions=group[executed][()],
        rewards=(last & success).astype(np.float64),
        terminations=last & success,
        truncations=last & (not success),
    )


def _design(data: Path, designs: set[tuple[float, ...]], camera: bool) -> str | list[float]:
    """The env's ``morph`` argument that made the episodes: collect.json's ``--morph`` where
    ``magic collect`` wrote the folder (``random`` draws each episode's design from its seed),
    else the one design all episodes share, else ``random``; with the camera mount where
    ``camera`` (the env's ``camera_design``)."""
    collected = data / "collect.json"
    spec = json.loads(collected.read_text()).get("morph") if collected.is_file() else None
    if spec == "random" or (spec is None and len(designs) != 1):
        return "random"
    if spec is None:
        return list(designs.pop())
    morph = Morphology.human() if spec == "human" else Morphology.from_any(json.loads(spec))
    return [float(x) for x in (morph.design_array() if camera else morph.to_array())]


@contextlib.contextmanager
def _datasets_root(path: Path) -> Iterator[None]:
    """Minari's MINARI_DATASETS_PATH set to ``path`` within the block (Minari reads it per call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def is_minari(folder: Path) -> bool:
    """Whether ``folder`` holds a finished Minari dataset."""
    return (Path(folder) / "data" / "metadata.json").is_file()


def export_minari(
    data: Path, name: str, data_format: str = "hdf5", overwrite: bool = False
) -> Path:
    """Writes the dataset folder ``data`` as the Minari dataset ``name``; returns its folder.

    Args:
        data: a morphgym dataset folder of format 3.
        name: the Minari dataset id, ``(namespace/)name-v<version>``.
        data_format: Minari's storage, ``hdf5`` or ``arrow``.
        overwrite: replace an earlier dataset of that id.

    Raises:
        ExportError: no readable shard of format 3 in ``data``, an episode without a final
            observation, shards of several envs or design widths, a malformed id, or a dataset
            of that id.
    """
    import minari
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces
    from minari.storage import get_dataset_path

    shards = source_shards(data, versions=(FINAL_OBSERVATION_VERSION,))
    env_ids = sorted({str(a["env_id"]) for a in shards})
    if len(env_ids) > 1:
        raise ExportError(f"a Minari dataset has one env; the shards of {data} hold {env_ids}")
    try:
        namespace = parse_dataset_id(name)[0]
    except (ValueError, TypeError):  # TypeError: minari 0.5.4 on an id without -v<version>
        raise ExportError(
            f"--name {name!r} is no Minari dataset id: (namespace/)name-v<version>, "
            "e.g. morphgym/reach-v0"
        ) from None
    names = design_names(shards[0])  # one for all shards (source_shards checks)
    designs = []  # each episode's, in order
    for group in episode_groups(data):
        check_design(group, names)
        designs.append(tuple(np.asarray(group.attrs["morph"]).tolist()))
    if not designs:
        raise ExportError(f"{data} holds no episode")
    camera = len(names) > len(LINKS)
    spec = gym.spec(env_ids[0])  # registered by importing morphgym
    kwargs: dict[str, Any] = {
        "image_size": int(shards[0]["image_size"]),
        "morph": _design(data, set(designs), camera),
    }
    if camera:  # only then: a dataset of link designs keeps the spec it had
        kwargs["camera_design"] = True
    spec = dataclasses.replace(spec, kwargs={**spec.kwargs, **kwargs})
    if namespace is not None and namespace not in list_local_namespaces():
        create_namespace(namespace)
    out = get_dataset_path(name)
    with staged(out, is_minari, overwrite, hidden=True) as tmp:
        with _datasets_root(tmp):
            dataset = None
            groups = tqdm(episode_groups(data), desc="export minari", unit="ep")
            for episode, group in enumerate(groups):
                buffer = [episode_buffer(group, episode)]  # one at a time: bounded memory
                if dataset is None:
                    dataset = minari.create_dataset_from_buffers(
                        name, buffer, env=spec, eval_env=spec, algorithm_name="morphgym",
                        description=f"morphgym {env_ids[0]} episodes exported from {data}",
                        data_format=data_format, jpeg_encoding=False,
                    )  # fmt: skip
                else:
                    dataset.update_dataset_from_buffer(buffer)
            if camera and dataset is not None:
                dataset.storage.update_episode_metadata(
                    [{"design_variables": list(names), "morph": list(d)} for d in designs]
                )
        os.replace(tmp / name / "data", tmp / "data")  # tmp becomes the dataset's own folder
        shutil.rmtree(tmp / Path(name).parts[0])
    return out
