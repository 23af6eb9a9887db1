"""Metric depth for geometry-aware corruptions: dataset depth, plane-sweep estimate, learned hook, on-disk cache."""
from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_file
from runners.config import cache_dir
from runners.corruptions.depth_errors import MissingDepthError, MissingWeightsError, frame_label  # noqa: F401


@runtime_checkable
class DepthProvider(Protocol):
    """Anything that returns HxW float32 metric depth (NaN = unknown) for a frame; ``parameters()`` keys its cache."""

    name: str

    def depth(self, sequence: Any, frame_index: int) -> np.ndarray: ...

    def parameters(self) -> dict[str, Any]: ...


def parameters_digest(parameters: dict[str, Any]) -> str:
    """Short stable hash of a provider's parameters (the cache key)."""
    text = json.dumps(parameters, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


class DatasetDepth:
    """The sequence's own depth maps (TUM: the depth frame associated to each RGB frame by timestamp)."""

    name = "dataset"

    def parameters(self) -> dict[str, Any]:
        return {"provider": self.name}

    def depth(self, sequence: Any, frame_index: int) -> np.ndarray:
        if getattr(sequence, "depth_paths", None) is None:
            raise MissingDepthError(f"{frame_label(sequence, frame_index)}: the sequence has no depth maps "
                                    f"(use PlaneSweepDepth or LearnedMonocularDepth)")
        depth = sequence.read_depth(frame_index)
        if depth is None:
            raise MissingDepthError(f"{frame_label(sequence, frame_index)}: no depth frame within the "
                                    f"association window of this frame's timestamp")
        depth = np.asarray(depth, dtype=np.float32)
        if not np.any(np.isfinite(depth) & (depth > 0)):
            raise MissingDepthError(f"{frame_label(sequence, frame_index)}: depth map has no valid pixel")
        return depth


class LearnedMonocularDepth:
    """Hook for a user-supplied monocular depth network: a ``torch.export`` archive (``.pt2``) or TorchScript file.

    The model takes a 1x3xHxW float RGB tensor in [0, 1] (optionally ImageNet-normalised) and returns depth or
    inverse depth (any of HxW, 1xHxW, 1x1xHxW); ``scale`` converts its output to metres. Weights are never
    downloaded: a missing file raises :class:`MissingWeightsError` naming it.
    """

    name = "learned_mono"
    IMAGENET_MEAN = (0.485, 0.456, 0.406)
    IMAGENET_STD = (0.229, 0.224, 0.225)

    def __init__(self, weights_path: str | Path | None, *, output: str = "depth", scale: float = 1.0,
                 input_size: tuple[int, int] | None = None, imagenet_normalise: bool = True,
                 device: str = "cpu") -> None:
        if output not in ("depth", "inverse_depth"):
            raise ValueError(f"output must be 'depth' or 'inverse_depth', got {output!r}")
        self.weights_path = None if weights_path is None else Path(weights_path)
        self.output, self.scale, self.input_size = output, float(scale), input_size
        self.imagenet_normalise, self.device = imagenet_normalise, device
        self._model = None

    def _require_weights(self) -> Path:
        if self.weights_path is None or not self.weights_path.is_file():
            raise MissingWeightsError(
                f"LearnedMonocularDepth: weights file {self.weights_path} does not exist; pass the path of a "
                f"TorchScript depth model you have downloaded yourself (nothing is downloaded automatically)")
        return self.weights_path

    def parameters(self) -> dict[str, Any]:
        weights = self._require_weights()
        return {"provider": self.name, "weights_sha256": sha256_file(weights), "output": self.output,
                "scale": self.scale, "input_size": self.input_size, "imagenet_normalise": self.imagenet_normalise}

    def _load(self):
        if self._model is None:
            weights = self._require_weights()
            import torch

            if weights.suffix == ".pt2":  # torch.export archive
                self._model = torch.export.load(str(weights)).module()
            else:  # TorchScript
                self._model = torch.jit.load(str(weights), map_location=self.device).eval()
        return self._model

    def depth(self, sequence: Any, frame_index: int) -> np.ndarray:
        model = self._load()
        import cv2
        import torch

        rgb = sequence.read_frame(frame_index, "rgb")
        height, width = rgb.shape[:2]
        net_in = cv2.resize(rgb, self.input_size[::-1], interpolation=cv2.INTER_AREA) if self.input_size else rgb
        tensor = torch.from_numpy(net_in.astype(np.float32) / 255.0).permute(2, 0, 1)[None]
        if self.imagenet_normalise:
            tensor = (tensor - torch.tensor(self.IMAGENET_MEAN)[:, None, None]) / \
                torch.tensor(self.IMAGENET_STD)[:, None, None]
        with torch.no_grad():
            raw = model(tensor.to(self.device))
        values = raw.detach().cpu().numpy().astype(np.float32).squeeze()
        if values.ndim != 2:
            raise ValueError(f"{self.weights_path}: model output has shape {tuple(raw.shape)}, expected one HxW map")
        values = cv2.resize(values, (width, height), interpolation=cv2.INTER_LINEAR)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = self.scale / values if self.output == "inverse_depth" else self.scale * values
        depth = depth.astype(np.float32)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return depth


class CachedDepth:
    """Per-frame on-disk cache around a provider: ``<root>/<sequence>/<provider>-<params hash>/<frame>.npy``.

    ``root`` defaults to ``<cache dir>/depth`` (``data/cache/depth``). Writes are atomic, so an interrupted
    run resumes from the frames already cached. ``hits``/``misses`` count lookups.
    """

    def __init__(self, provider: Any, root: str | Path | None = None) -> None:
        self.provider = provider
        self.root = Path(root) if root is not None else cache_dir() / "depth"
        self.name = provider.name
        self.hits = 0
        self.misses = 0

    def parameters(self) -> dict[str, Any]:
        """The wrapped provider's parameters (the cache is transparent)."""
        return self.provider.parameters()

    def folder(self, sequence: Any) -> Path:
        parameters = self.provider.parameters()
        return self.root / str(sequence.name) / f"{self.provider.name}-{parameters_digest(parameters)}"

    def path(self, sequence: Any, frame_index: int) -> Path:
        """The cache file; a provider whose result depends on other frames (``frame_key``) names them in it,
        so a shortened sequence (``Sequence.head``) never reuses depth computed from frames it lacks."""
        frame_key = getattr(self.provider, "frame_key", None)
        suffix = f"-{frame_key(sequence, frame_index)}" if frame_key is not None else ""
        return self.folder(sequence) / f"{int(frame_index):06d}{suffix}.npy"

    def depth(self, sequence: Any, frame_index: int) -> np.ndarray:
        path = self.path(sequence, frame_index)
        if path.is_file():
            try:
                cached = np.load(path, allow_pickle=False)
            except (OSError, ValueError) as error:
                raise ValueError(f"{path}: unreadable depth cache file ({error}); delete it to recompute") from error
            self.hits += 1
            return cached
        self.misses += 1
        depth = np.asarray(self.provider.depth(sequence, frame_index), dtype=np.float32)
        buffer = io.BytesIO()
        np.save(buffer, depth, allow_pickle=False)
        atomic_write_bytes(path, buffer.getvalue())
        sidecar = path.parent / "provider.json"
        if not sidecar.is_file():
            atomic_write_json(sidecar, {"sequence": str(sequence.name), **self.provider.parameters()})
        return depth


def default_provider(sequence: Any, cache_root: str | Path | None = None) -> Any:
    """The sequence's own depth when it has some, else the plane sweep from ground-truth poses, cached per frame
    under ``cache_root`` (default ``data/cache/depth``)."""
    if getattr(sequence, "depth_paths", None) is not None:
        return DatasetDepth()
    from runners.corruptions.plane_sweep import PlaneSweepDepth

    return CachedDepth(PlaneSweepDepth(), root=cache_root)


def depth_errors(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Standard depth metrics on pixels valid in both maps: AbsRel, RMSE [m], delta<1.25 and coverage."""
    est = np.asarray(estimate, dtype=np.float64)
    gt = np.asarray(truth, dtype=np.float64)
    if est.shape != gt.shape:
        raise ValueError(f"estimate shape {est.shape} differs from ground truth shape {gt.shape}")
    truth_valid = np.isfinite(gt) & (gt > 0)
    both = truth_valid & np.isfinite(est) & (est > 0)
    if not both.any():
        return {"abs_rel": float("nan"), "rmse_m": float("nan"), "delta_1.25": float("nan"),
                "coverage": 0.0, "pixels": 0}
    e, g = est[both], gt[both]
    ratio = np.maximum(e / g, g / e)
    return {"abs_rel": float(np.mean(np.abs(e - g) / g)), "rmse_m": float(np.sqrt(np.mean((e - g) ** 2))),
            "delta_1.25": float(np.mean(ratio < 1.25)), "coverage": float(both.sum() / truth_valid.sum()),
            "pixels": int(both.sum())}



def __getattr__(name: str):
    """Lazily re-export the plane-sweep provider (it imports this module's errors, so no import at the top)."""
    if name in ("PlaneSweepDepth", "PlaneSweepParameters", "frame_poses"):
        from runners.corruptions import plane_sweep

        return getattr(plane_sweep, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
