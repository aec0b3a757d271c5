"""DAgger's aggregated data set: frame-stack observations with the expert's action for each.

Consecutive observations of one environment share ``depth - 1`` frames (a stack is the last
``depth`` local views, one per decision), so :class:`LabelledFrames` stores every frame once and
each sample as ``depth`` indices into the frame array: a 4-stack costs one 84 x 84 frame
(7 KB) per sample instead of four, which is what lets DAgger keep every round's states (a
million samples in about 7 GB).

The data set only grows (DAgger aggregates), so it is saved as numbered shards, one per call of
:meth:`LabelledFrames.save_shard`, each holding the frames and samples added since the previous
one; :meth:`LabelledFrames.load` concatenates the first ``n_shards`` of them (a shard written
after the last checkpoint is ignored, and overwritten when that round is redone).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SHARD_FORMAT = "herd-labelled-frames-v1"


class DatasetError(ValueError):
    """A shard is missing, corrupt or inconsistent (names the file)."""


def shard_path(directory, k: int) -> Path:
    return Path(directory) / f"data_{k:04d}.npz"


class LabelledFrames:
    """Growing set of ``(depth, H, W)`` uint8 observations and int64 labels, frames deduplicated.

    Args:
        depth: frames per observation stack (4).
        frame_shape: ``(H, W)`` of one frame.
        n_actions: labels must lie in ``0..n_actions-1``.
    """

    def __init__(self, depth: int = 4, frame_shape: tuple[int, int] = (84, 84), n_actions: int = 8):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.depth = int(depth)
        self.frame_shape = tuple(int(s) for s in frame_shape)
        self.n_actions = int(n_actions)
        self._frames = np.zeros((1024,) + self.frame_shape, np.uint8)
        self._index = np.zeros((1024, self.depth), np.int64)
        self._label = np.zeros(1024, np.int64)
        self._round = np.zeros(1024, np.int32)
        self.n_frames = 0
        self.n_samples = 0
        self._saved = (0, 0)  # (frames, samples) already in shards
        self.n_shards = 0
        self._last: dict[int, np.ndarray] = {}  # stream id -> frame indices of its last stack

    def __len__(self) -> int:
        return self.n_samples

    # -- growing -----------------------------------------------------------------------
    @staticmethod
    def _grow(arr: np.ndarray, need: int) -> np.ndarray:
        if need <= len(arr):
            return arr
        out = np.zeros((max(need, 2 * len(arr)),) + arr.shape[1:], arr.dtype)
        out[:len(arr)] = arr
        return out

    def _add_frames(self, frames: np.ndarray) -> np.ndarray:
        k = len(frames)
        self._frames = self._grow(self._frames, self.n_frames + k)
        self._frames[self.n_frames:self.n_frames + k] = frames
        idx = np.arange(self.n_frames, self.n_frames + k)
        self.n_frames += k
        return idx

    def add(self, obs: np.ndarray, labels: np.ndarray, streams=None, round_: int = 0) -> None:
        """Append observations ``(B, depth, H, W)`` uint8 with labels ``(B,)``.

        ``streams (B,)`` names the environment each row comes from (None = each row on its own):
        when a row's older ``depth - 1`` frames equal its stream's previous newest ``depth - 1``
        frames, only its newest frame is stored; otherwise (a new episode, a new stream) all of
        its distinct frames are. ``round_`` is recorded per sample (DAgger's iteration)."""
        obs = np.asarray(obs)
        labels = np.asarray(labels)
        if obs.dtype != np.uint8 or obs.ndim != 4 or obs.shape[1:] != (self.depth,) + self.frame_shape:
            raise ValueError(f"obs must be uint8 (B, {self.depth}, {self.frame_shape[0]}, {self.frame_shape[1]}), "
                             f"got {obs.dtype} {obs.shape}")
        if labels.shape != (len(obs),) or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(f"labels must be {len(obs)} integers, got {labels.dtype} {labels.shape}")
        if np.any((labels < 0) | (labels >= self.n_actions)):
            raise ValueError(f"labels must lie in 0..{self.n_actions - 1}, got {labels}")
        streams = [None] * len(obs) if streams is None else list(streams)
        if len(streams) != len(obs):
            raise ValueError(f"streams must name {len(obs)} rows, got {len(streams)}")
        n = len(obs)
        self._index = self._grow(self._index, self.n_samples + n)
        self._label = self._grow(self._label, self.n_samples + n)
        self._round = self._grow(self._round, self.n_samples + n)
        for j in range(n):
            last = self._last.get(streams[j]) if streams[j] is not None else None
            if last is not None and np.array_equal(self._frames[last[1:]], obs[j, :-1]):
                idx = np.concatenate([last[1:], self._add_frames(obs[j, -1:])])
            else:
                idx = np.empty(self.depth, np.int64)
                for d in range(self.depth):  # the start of an episode repeats its first frame
                    if d and np.array_equal(obs[j, d], obs[j, d - 1]):
                        idx[d] = idx[d - 1]
                    else:
                        idx[d] = self._add_frames(obs[j, d:d + 1])[0]
            self._index[self.n_samples] = idx
            self._label[self.n_samples] = labels[j]
            self._round[self.n_samples] = round_
            self.n_samples += 1
            if streams[j] is not None:
                self._last[streams[j]] = idx

    def forget_streams(self) -> None:
        """Forget every stream's last stack (the next row of each is stored in full)."""
        self._last.clear()

    # -- reading -----------------------------------------------------------------------
    def observations(self, idx) -> np.ndarray:
        """The stacks ``(len(idx), depth, H, W)`` of samples ``idx``."""
        return self._frames[self._index[np.asarray(idx)]]

    def labels(self, idx=None) -> np.ndarray:
        return self._label[:self.n_samples].copy() if idx is None else self._label[np.asarray(idx)]

    def rounds(self) -> np.ndarray:
        """The DAgger round of every sample ``(n_samples,)``."""
        return self._round[:self.n_samples].copy()

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A uniform batch ``(obs, labels)`` drawn with replacement."""
        if self.n_samples == 0:
            raise ValueError("cannot sample from an empty data set")
        idx = rng.integers(0, self.n_samples, size=batch)
        return self.observations(idx), self._label[idx]

    @property
    def nbytes(self) -> int:
        return self.n_frames * int(np.prod(self.frame_shape)) + self.n_samples * (8 * self.depth + 12)

    # -- shards --------------------------------------------------------------------------
    def save_shard(self, directory) -> Path:
        """Write the frames and samples added since the last shard as shard ``n_shards``."""
        f0, s0 = self._saved
        path = shard_path(directory, self.n_shards)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, format=np.array(SHARD_FORMAT), depth=np.array(self.depth), frame_offset=np.array(f0),
                 frames=self._frames[f0:self.n_frames], index=self._index[s0:self.n_samples],
                 label=self._label[s0:self.n_samples], round=self._round[s0:self.n_samples])
        tmp.replace(path)
        self._saved = (self.n_frames, self.n_samples)
        self.n_shards += 1
        return path

    @classmethod
    def load(cls, directory, n_shards: int, n_actions: int = 8) -> "LabelledFrames":
        """The data set made of shards ``0..n_shards-1`` of ``directory``; DatasetError naming
        the shard when one is missing, corrupt or does not continue the previous ones."""
        data: LabelledFrames | None = None
        for k in range(n_shards):
            path = shard_path(directory, k)
            if not path.is_file():
                raise DatasetError(f"data shard {path} is missing (the checkpoint lists {n_shards} shards)")
            try:
                with np.load(path, allow_pickle=False) as z:
                    if str(z["format"]) != SHARD_FORMAT:
                        raise DatasetError(f"{path} is not a {SHARD_FORMAT} shard")
                    part = {key: z[key] for key in ("depth", "frame_offset", "frames", "index", "label", "round")}
            except DatasetError:
                raise
            except Exception as err:
                raise DatasetError(f"data shard {path} is corrupt or unreadable: {err}") from err
            if data is None:
                data = cls(int(part["depth"]), part["frames"].shape[1:], n_actions)
            ok = (int(part["depth"]) == data.depth and part["frames"].shape[1:] == data.frame_shape
                  and int(part["frame_offset"]) == data.n_frames and part["index"].shape[1:] == (data.depth,)
                  and len(part["label"]) == len(part["index"]) == len(part["round"]))
            n_frames = data.n_frames + len(part["frames"])
            if not ok or (len(part["index"]) and (part["index"].min() < 0 or part["index"].max() >= n_frames)):
                raise DatasetError(f"data shard {path} does not continue shards 0..{k - 1}")
            if len(part["label"]) and (part["label"].min() < 0 or part["label"].max() >= n_actions):
                raise DatasetError(f"data shard {path} has labels outside 0..{n_actions - 1}")
            data._add_frames(part["frames"])
            n = len(part["label"])
            for name, arr in (("_index", part["index"]), ("_label", part["label"]), ("_round", part["round"])):
                setattr(data, name, cls._grow(getattr(data, name), data.n_samples + n))
                getattr(data, name)[data.n_samples:data.n_samples + n] = arr
            data.n_samples += n
            data._saved = (data.n_frames, data.n_samples)
            data.n_shards += 1
        if data is None:
            raise DatasetError(f"no data shards to load in {directory}")
        return data
