"""The data and video files of a LeRobot v3.0 dataset, as ``lerobot.datasets`` lays them out:
``chunk-CCC/file-FFF`` numbering (1000 files a chunk), a new file once one holds its size limit,
the frame parquet files (one row group per episode) and the onboard camera's mp4 files."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from morphgym import constants as C
from morphgym.errors import ExportError

#: lerobot wants an integer fps; frames are the env's control steps.
FPS = round(C.CONTROL_HZ)
IMAGE = "observation.images.onboard"  # the one camera feature
CHUNKS_SIZE = 1000  # files per chunk folder (lerobot's DEFAULT_CHUNK_SIZE)
DATA_FILE_MB = 100  # a data file closes once it holds this much [MiB]
VIDEO_FILE_MB = 200  # a video file closes once it holds this much [MiB]
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
#: ``--video`` → (PyAV encoder, its options): lerobot's encode_video_frames settings.
ENCODERS: dict[str, tuple[str, dict[str, str]]] = {
    "av1": ("libsvtav1", {"g": "2", "crf": "30", "preset": "12"}),
    "h264": ("libx264", {"g": "2", "crf": "30"}),
}


@dataclasses.dataclass
class _Files:
    """lerobot's ``chunk-CCC/file-FFF`` numbering of one kind of file: the next file once the
    current one holds ``limit_mb``."""

    template: str
    limit_mb: int
    chunk: int = 0
    file: int = 0

    def path(self, root: Path) -> Path:
        return root / self.template.format(
            video_key=IMAGE, chunk_index=self.chunk, file_index=self.file
        )

    def full(self, root: Path) -> bool:
        path = self.path(root)
        return path.exists() and path.stat().st_size >= self.limit_mb * 2**20

    def advance(self) -> None:
        self.chunk, self.file = divmod(self.chunk * CHUNKS_SIZE + self.file + 1, CHUNKS_SIZE)

    def indices(self, prefix: str) -> dict[str, int]:
        return {f"{prefix}/chunk_index": self.chunk, f"{prefix}/file_index": self.file}


class DataFiles:
    """The frame parquet files: one row group per episode."""

    def __init__(self, root: Path, feats: dict[str, dict[str, Any]]) -> None:
        import pyarrow as pa

        self.root, self.files = root, _Files(DATA_PATH, DATA_FILE_MB)
        self.writer: Any = None  # the open file's pyarrow.parquet.ParquetWriter
        self.columns = {k: ft for k, ft in feats.items() if ft["dtype"] != "video"}
        hf = {k: _hf_feature(ft) for k, ft in self.columns.items()}
        self.schema = pa.schema(
            [(k, _arrow_type(ft)) for k, ft in self.columns.items()],
            # the features as Hugging Face datasets stores them, so that it decodes the images
            metadata={"huggingface": json.dumps({"info": {"features": hf}})},
        )

    def add(self, frames: dict[str, np.ndarray]) -> dict[str, int]:
        """Writes an episode's frames; returns its ``data/…`` file indices."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self.writer is not None and self.files.full(self.root):
            self.close()
            self.files.advance()
        if self.writer is None:
            self.files.path(self.root).parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(self.files.path(self.root), self.schema)
        arrays = [_arrow_column(frames[k], ft) for k, ft in self.columns.items()]
        self.writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        return self.files.indices("data")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class VideoFiles:
    """The onboard camera's mp4 files: consecutive episodes' frames, pts = frame number in the file."""

    def __init__(self, root: Path, codec: str) -> None:
        import av

        self.encoder, self.options = ENCODERS[codec]
        try:
            av.codec.Codec(self.encoder, "w")
        except av.codec.codec.UnknownCodecError:
            raise ExportError(
                f"--video {codec}: this PyAV build (av {av.__version__}) has no {self.encoder} "
                f"encoder; use --video none or another of {sorted(ENCODERS)}"
            ) from None
        self.root, self.files = root, _Files(VIDEO_PATH, VIDEO_FILE_MB)
        self.container: Any = None
        self.frames = 0  # frames in the open file

    def add(self, images: np.ndarray) -> dict[str, Any]:
        """Encodes an episode's frames (T, H, W, 3); returns its ``videos/…`` columns."""
        import av

        key = f"videos/{IMAGE}"
        if self.container is not None and self.files.full(self.root):
            self.close()
            self.files.advance()
        if self.container is None:
            path = self.files.path(self.root)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.container = av.open(str(path), "w")
            self.stream = self.container.add_stream(self.encoder, FPS, options=self.options)
            self.stream.pix_fmt = "yuv420p"
            self.stream.height, self.stream.width = images.shape[1:3]
            self.frames = 0
        start = self.frames / FPS
        for image in images:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = self.frames
            self.container.mux(self.stream.encode(frame))
            self.frames += 1
        return self.files.indices(key) | {
            f"{key}/from_timestamp": start,
            f"{key}/to_timestamp": self.frames / FPS,
        }

    def info(self) -> dict[str, Any]:
        """The feature's ``info`` as lerobot's get_video_info reports it."""
        return {
            "video.height": self.stream.height,
            "video.width": self.stream.width,
            "video.codec": self.stream.codec_context.codec.canonical_name,
            "video.pix_fmt": self.stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": FPS,
            "video.channels": 3,
            "has_audio": False,
        }

    def close(self) -> None:
        if self.container is not None:
            self.container.mux(self.stream.encode())  # flush
            self.container.close()
            self.container = None


def _arrow_type(ft: dict[str, Any]) -> Any:
    import pyarrow as pa

    if ft["dtype"] == "image":  # Hugging Face's Image: the encoded file and its name
        return pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    value = pa.from_numpy_dtype(np.dtype(ft["dtype"]))
    return value if ft["shape"] == [1] else pa.list_(value, ft["shape"][0])


def _arrow_column(values: np.ndarray, ft: dict[str, Any]) -> Any:
    import pyarrow as pa

    if ft["dtype"] == "image":
        return pa.array([{"bytes": _png(v), "path": None} for v in values], _arrow_type(ft))
    flat = pa.array(np.ascontiguousarray(values, dtype=ft["dtype"]).reshape(-1))
    return flat if ft["shape"] == [1] else pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0])


def _hf_feature(ft: dict[str, Any]) -> dict[str, Any]:
    """A feature as ``datasets.Features.to_dict`` (datasets 4) writes it."""
    if ft["dtype"] == "image":
        return {"_type": "Image"}
    value = {"dtype": ft["dtype"], "_type": "Value"}
    return (
        value
        if ft["shape"] == [1]
        else {"feature": value, "length": ft["shape"][0], "_type": "List"}
    )


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", compress_level=1)  # lerobot's level
    return buffer.getvalue()
