"""A LeRobotDataset (codebase v3.0) of lira-hw episodes: parquet frames, an MP4 camera video, JSON metadata.

LeRobot's own writer (``lerobot``, or the standalone ``lerobot-dataset``) needs torchvision, which
does not load beside the torch that lira-hw learns with, and its dependencies want numpy 2 where
lira-hw pins numpy 1. So the same layout is written here with pyarrow and PyAV, as LeRobot's writer
lays it out: one data file, one episodes file and one video file for the whole dataset (chunk 000,
file 000), the statistics LeRobot computes (min, max, mean, std, count and the 1/10/50/90/99 %
quantiles of every column but text, per episode and over the dataset; the camera's per channel in
[0, 1]), and ``info.json`` with the fps, the features, the robot type and the lira-hw version.
LeRobot's own loader, ``LeRobotDataset(repo_id, root=DIR)``, reads it (tests/test_export_lerobot.py).

The dataset is written beside ``out`` and moved into place only once complete, so a failed export
leaves nothing half-written; an existing dataset is replaced only when asked to.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

import lira_hw
from tools.logs.episodes import Episode, ExportError, lira_columns, policy_names

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "rosbot"
CAMERA = "observation.images.camera"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot's DEFAULT_QUANTILES
CODEC, PIX_FMT = "libx264", "yuv420p"
# A keyframe every other frame, as LeRobot encodes (cheap random access); CRF 10 keeps a grey level
# within about one of the logged frame.
CODEC_OPTIONS = {"g": "2", "crf": "10", "preset": "medium"}
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
VIDEO = f"videos/{CAMERA}/chunk-000/file-000.mp4"
INDEX_FEATURES = {  # LeRobot's DEFAULT_FEATURES: every dataset has them
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
TWIST = ["linear", "angular"]


def features(episodes: Sequence[Episode], policies: list[str]) -> dict[str, dict[str, Any]]:
    """The LeRobot features of the dataset (without the index columns)."""
    height, width, channels = episodes[0].images.shape[1:]
    beams = episodes[0].scan.shape[1]
    flag: dict[str, Any] = {"dtype": "bool", "shape": [1], "names": None}
    text: dict[str, Any] = {"dtype": "string", "shape": [1], "names": None}
    return {
        CAMERA: {
            "dtype": "video",
            "shape": [height, width, channels],
            "names": ["height", "width", "channels"],
        },
        "observation.scan": {
            "dtype": "float32",
            "shape": [beams],
            "names": [f"beam_{k}" for k in range(beams)],
        },
        "observation.state": {"dtype": "float32", "shape": [2], "names": TWIST},
        "action": {"dtype": "float32", "shape": [2], "names": TWIST},
        "lira.source": text,
        "lira.label_source": text,
        "lira.labelled": flag,
        "lira.label": {"dtype": "float32", "shape": [2], "names": TWIST},
        "lira.blue": flag,
        "lira.green": flag,
        "lira.queried": flag,
        "lira.variance": {"dtype": "float32", "shape": [len(policies)], "names": policies},
        "lira.theta": {"dtype": "float32", "shape": [1], "names": None},
        "lira.stamp": {"dtype": "float64", "shape": [1], "names": None},
    }


def write_dataset(
    episodes: Sequence[Episode],
    out: Path,
    *,
    fps: int,
    repo_id: str,
    force: bool = False,
    advance: Callable[[int], None] | None = None,
) -> Path:
    """Write ``episodes`` as a LeRobotDataset at ``out``, atomically; ``advance(n)`` after n frames."""
    check_out(out, force)
    if not episodes:
        raise ExportError("no episodes to export")
    sizes = {e.log: e.images.shape[1:] for e in episodes}
    if len(set(sizes.values())) > 1:  # one video stream, one feature shape
        listed = ", ".join(f"{log} {h}x{w}" for log, (h, w, _) in sizes.items())
        raise ExportError(f"the laps' camera frames differ in size ({listed}): export each size on its own")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        built = work / "dataset"
        try:
            _write(episodes, built, fps, repo_id, advance or (lambda n: None))
        except OSError as exc:  # a full disk, a file size limit, a directory that cannot be written
            raise ExportError(f"cannot write {out}: {exc.strerror or exc}; nothing written") from None
        if out.exists():
            out.rename(work / "replaced")
        built.rename(out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def check_installed() -> None:
    """``ExportError`` naming the extra to install when pyarrow or PyAV is missing."""
    import importlib.util

    missing = [name for name in ("pyarrow", "av") if importlib.util.find_spec(name) is None]
    if missing:
        raise ExportError(
            f"writing a LeRobot dataset needs {' and '.join(missing)}: pip install 'lira-hw[export]'"
        )


def check_out(out: Path, force: bool) -> None:
    """``ExportError`` unless ``out`` is free, or (with ``force``) a dataset or an empty directory."""
    if not out.exists():
        return
    if not force:
        raise ExportError(f"{out} exists: give --force to replace it")
    if out.is_dir() and (not any(out.iterdir()) or (out / "meta" / "info.json").is_file()):
        return
    raise ExportError(f"{out} exists and is not a LeRobot dataset: not replacing it, even with --force")


def _write(
    episodes: Sequence[Episode], root: Path, fps: int, repo_id: str, advance: Callable[[int], None]
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    policies = policy_names(episodes)
    feats = {**features(episodes, policies), **INDEX_FEATURES}
    tasks = list(dict.fromkeys(e.task for e in episodes))
    columns, episode_rows, stats = [], [], []
    start = 0
    video = _Video(root / VIDEO, fps, episodes[0].images.shape[1:3])
    try:
        for index, episode in enumerate(episodes):
            n = len(episode)
            cols = _columns(episode, policies, index, start, tasks.index(episode.task), fps)
            from_ts = video.seconds
            for k in range(0, n, 50):
                video.add(episode.images[k : k + 50])
                advance(min(50, n - k))
            ep_stats = {key: _stats(values, feats[key]) for key, values in cols.items() if key in feats}
            ep_stats = {k: v for k, v in ep_stats.items() if v is not None}
            ep_stats[CAMERA] = _image_stats(episode.images)
            stats.append(ep_stats)
            episode_rows.append(
                {
                    "episode_index": index,
                    "tasks": [episode.task],
                    "length": n,
                    "data/chunk_index": 0,
                    "data/file_index": 0,
                    "dataset_from_index": start,
                    "dataset_to_index": start + n,
                    f"videos/{CAMERA}/chunk_index": 0,
                    f"videos/{CAMERA}/file_index": 0,
                    f"videos/{CAMERA}/from_timestamp": from_ts,
                    f"videos/{CAMERA}/to_timestamp": from_ts + n / fps,
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                    **{
                        f"stats/{key}/{name}": value.tolist()
                        for key, s in ep_stats.items()
                        for name, value in s.items()
                    },
                }
            )
            columns.append(cols)
            start += n
    finally:
        video.close()
    data = {key: np.concatenate([c[key] for c in columns]) for key in columns[0]}
    _parquet(pq, root / DATA, pa.table({key: _arrow(pa, data[key], feats[key]) for key in data}))
    _parquet(pq, root / EPISODES, pa.Table.from_pylist(episode_rows))
    _parquet(pq, root / "meta/tasks.parquet", _tasks(pa, tasks))
    _json(
        root / "meta/stats.json",
        {k: {s: v.tolist() for s, v in d.items()} for k, d in _aggregate(stats).items()},
    )
    feats[CAMERA]["info"] = video.info()
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes),
        "total_frames": start,
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": feats,
        "lira_hw": {"version": lira_hw.__version__, "repo_id": repo_id, "logs": [e.log for e in episodes]},
    }
    _json(root / "meta/info.json", info)


def _columns(
    episode: Episode, policies: list[str], index: int, start: int, task: int, fps: int
) -> dict[str, np.ndarray]:
    n = len(episode)
    frames = np.arange(n)
    return {
        "observation.scan": episode.scan,
        "observation.state": episode.state,
        "action": episode.action,
        **lira_columns(episode, policies),
        "timestamp": (frames / fps).astype(np.float32),
        "frame_index": frames.astype(np.int64),
        "episode_index": np.full(n, index, dtype=np.int64),
        "index": (start + frames).astype(np.int64),
        "task_index": np.full(n, task, dtype=np.int64),
    }


# ---------------------------------------------------------------------------------------------
# Statistics, as LeRobot's compute_episode_stats and aggregate_stats define them


def _stats(values: np.ndarray, feature: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """Per-dimension min, max, mean, std, count and quantiles of a column; None for text."""
    if feature["dtype"] == "string":
        return None
    x = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    return {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)]),
        **{name: np.quantile(x, q, axis=0) for name, q in zip(_quantile_names(), QUANTILES, strict=True)},
    }


def _quantile_names() -> list[str]:
    return [f"q{round(q * 100):02d}" for q in QUANTILES]


def _image_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel statistics in [0, 1] over LeRobot's sample of an episode's frames, shaped (3, 1, 1)."""
    n = len(images)
    samples = max(min(n, 100), min(int(n**0.75), 10_000))  # LeRobot's estimate_num_samples
    picked = images[np.round(np.linspace(0, n - 1, samples)).astype(int)]
    x = picked.transpose(3, 0, 1, 2).reshape(3, -1).astype(np.float64) / 255.0
    shaped = {
        "min": x.min(axis=1),
        "max": x.max(axis=1),
        "mean": x.mean(axis=1),
        "std": x.std(axis=1),
        **{name: np.quantile(x, q, axis=1) for name, q in zip(_quantile_names(), QUANTILES, strict=True)},
    }
    return {**{k: v.reshape(3, 1, 1) for k, v in shaped.items()}, "count": np.array([len(picked)])}


def _aggregate(
    per_episode: Sequence[Mapping[str, Mapping[str, np.ndarray]]],
) -> dict[str, dict[str, np.ndarray]]:
    """The dataset's statistics from its episodes': extremes, count-weighted means, pooled variance,
    count-weighted quantiles."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in per_episode[0]:
        eps = [s[key] for s in per_episode]
        counts = np.array([float(s["count"][0]) for s in eps])
        w = (counts / counts.sum()).reshape(-1, *([1] * eps[0]["mean"].ndim))
        means = np.stack([s["mean"] for s in eps])
        mean = (w * means).sum(axis=0)
        variance = (w * (np.stack([s["std"] for s in eps]) ** 2 + (means - mean) ** 2)).sum(axis=0)
        out[key] = {
            "min": np.min(np.stack([s["min"] for s in eps]), axis=0),
            "max": np.max(np.stack([s["max"] for s in eps]), axis=0),
            "mean": mean,
            "std": np.sqrt(variance),
            "count": np.array([int(counts.sum())]),
            **{
                f"q{round(q * 100):02d}": (w * np.stack([s[f"q{round(q * 100):02d}"] for s in eps])).sum(
                    axis=0
                )
                for q in QUANTILES
            },
        }
    return out


# ---------------------------------------------------------------------------------------------
# Files


class _Video:
    """The camera's frames of every episode, one after the other, in one MP4 at ``fps``."""

    def __init__(self, path: Path, fps: int, size: tuple[int, int]) -> None:
        import av

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.frames, self.fps = path, 0, fps
        self._container = av.open(str(path), "w")
        self._stream = self._container.add_stream(CODEC, rate=Fraction(fps), options=CODEC_OPTIONS)
        self._stream.height, self._stream.width = size
        self._stream.pix_fmt = PIX_FMT
        self._stream.time_base = Fraction(1, fps)
        self._av = av

    @property
    def seconds(self) -> float:
        """Where the next frame goes in the video [s]."""
        return self.frames / self.fps

    def add(self, images: np.ndarray) -> None:
        """Encode HxWx3 uint8 frames, each 1 / fps after the last."""
        for image in images:
            frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = self.frames
            self.frames += 1
            self._container.mux(self._stream.encode(frame))

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        if self._container is not None:
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._container = None

    def info(self) -> dict[str, Any]:
        """The ``info`` LeRobot keeps of a video feature, read back from the file."""
        with self._av.open(str(self.path)) as f:
            s = f.streams.video[0]
            return {
                "video.height": s.height,
                "video.width": s.width,
                "video.codec": s.codec_context.name,
                "video.pix_fmt": s.pix_fmt,
                "video.is_depth_map": False,
                "video.fps": self.fps,
                "video.channels": 3,
                "has_audio": bool(f.streams.audio),
            }


def _arrow(pa: Any, values: np.ndarray, feature: Mapping[str, Any]) -> Any:
    """A column as HF datasets types it: a value for shape [1], a fixed-size list for a vector."""
    types = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}
    if feature["dtype"] == "string":
        return pa.array(list(values), type=pa.string())
    kind = types[feature["dtype"]]
    if feature["shape"] == [1]:
        return pa.array(np.asarray(values).reshape(-1), type=kind)
    flat = pa.array(np.asarray(values).reshape(-1), type=kind)
    return pa.FixedSizeListArray.from_arrays(flat, feature["shape"][0])


def _parquet(pq: Any, path: Path, table: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def _tasks(pa: Any, tasks: list[str]) -> Any:
    """The table of ``meta/tasks.parquet``: task_index by task text, the text as the pandas index (as
    LeRobot reads it)."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "__index_level_0__": tasks})
    pandas = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "pandas_version": "2.2.0",
    }
    return table.replace_schema_metadata({"pandas": json.dumps(pandas)})


def _json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=4) + "\n")
