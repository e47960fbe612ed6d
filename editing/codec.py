"""Chunked encode and decode of a StyleAutoencoderModule at inference: the latent type, the device choice
and the memory bounds every editing operation goes through.

The module is duck-typed: ``encode(cloud (B, N, 4)) -> {"handles": (B, k, 3), "style": (B, S), ...}``,
``decoder_cache(handles (B, k, 3), style (B, S))``, ``decode_cached(cache, xyz (B, N, 3)) -> (B, N)`` and, for
the decoder fit of :func:`fit_handles`, ``fit_latent(samples, handles, style, steps, lr, fit_style)``.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

#: Uniform SDF samples and edit targets live in this box (paper: [-1.1, 1.1]^3).
BOX_BOUND = 1.1
#: Points decoded per forward pass (latents x points); keeps memory bounded on a 2-core CPU.
MAX_POINTS_PER_PASS = 262_144
#: Points encoded per forward pass (latents x points): 16 clouds of 4096 points.
MAX_ENCODE_POINTS_PER_PASS = 65_536
#: The decoder fit of a re-projection (`fit_handles`): Adam's learning rate at the start (normalised units per step)
#: and the samples nearest the surface it compares.
FIT_LR = 0.01
FIT_POINTS = 512
#: Lightning accelerator names that mean "the current CUDA device".
_CUDA_NAMES = ("gpu", "cuda")


@dataclass
class Latent:
    """A shape's latent code.

    handles: (k, 3) float32 tensor, the handle points (on the surface, normalised coordinates).
    style: (S,) float32 tensor, the style vector.
    """

    handles: torch.Tensor
    style: torch.Tensor

    def __post_init__(self) -> None:
        self.handles = torch.as_tensor(self.handles, dtype=torch.float32).detach().cpu()
        self.style = torch.as_tensor(self.style, dtype=torch.float32).detach().cpu()
        if self.handles.ndim != 2 or self.handles.shape[1] != 3:
            raise ValueError(f"Latent.handles must have shape (k, 3), got {tuple(self.handles.shape)}")
        if self.style.ndim != 1:
            raise ValueError(f"Latent.style must have shape (S,), got {tuple(self.style.shape)}")

    def clone(self) -> Latent:
        return Latent(self.handles.clone(), self.style.clone())


def resolve_device(device: str | torch.device | None = "auto") -> torch.device:
    """The torch device for a device or Lightning accelerator name.

    "auto" or None: CUDA when available, else the CPU; "cpu"; "gpu" / "cuda": the current CUDA device;
    "cuda:N"; "mps"; or a torch.device. Raises ValueError naming the value when it is unknown or names a
    device this machine does not have (so a run configured for a GPU fails before any work on a CPU box).
    """
    if isinstance(device, torch.device):
        name = str(device)
    else:
        name = "auto" if device is None else str(device).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name in _CUDA_NAMES:
        name = "cuda"
    try:
        resolved = torch.device(name)
    except (RuntimeError, ValueError):
        raise ValueError(f"unknown device {device!r}: use auto, cpu, gpu, cuda, cuda:N or mps") from None
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {device!r} asks for CUDA, but torch sees no CUDA device here "
                f"(torch {torch.__version__}); use cpu or auto"
            )
        if resolved.index is not None and resolved.index >= torch.cuda.device_count():
            raise ValueError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    elif resolved.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device {device!r} asks for Apple's MPS, which is not available here; use cpu or auto")
    elif resolved.type != "cpu":
        raise ValueError(
            f"device {device!r} is not supported by the editing API: use auto, cpu, gpu, cuda, cuda:N or mps"
        )
    return resolved


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of a module's first parameter (the CPU for a module without parameters)."""
    for p in module.parameters():
        return p.device
    return torch.device("cpu")


@contextlib.contextmanager
def inference_mode(module: torch.nn.Module) -> Iterator[None]:
    """no_grad with the module in eval mode, its previous train/eval mode restored after (callbacks call the
    editing API on a module that is training)."""
    was_training = module.training
    module.eval()
    try:
        with torch.no_grad():
            yield
    finally:
        module.train(was_training)


def inference(method: Callable) -> Callable:
    """Run a method of an object with a ``module`` attribute (a ShapeEditor) under :func:`inference_mode`;
    module-level functions whose first argument is the editor use it the same way."""

    @functools.wraps(method)
    def wrapper(owner: Any, *args: Any, **kwargs: Any) -> Any:
        with inference_mode(owner.module):
            return method(owner, *args, **kwargs)

    return wrapper


def encode_sdf(
    module: torch.nn.Module, positions: torch.Tensor, sdf: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """sdf (B, n) at positions (n, 3) -> handles (B, k, 3), style (B, S) on the module's device (the trained
    encoders).

    Latents go through the encoder in chunks of at most MAX_ENCODE_POINTS_PER_PASS points (PointNet keeps a
    (B, n, width) activation per layer).
    """
    with inference_mode(module):
        device = module_device(module)
        sdf = sdf.to(device, torch.float32)
        pos = positions.to(device, torch.float32)
        chunk = max(1, MAX_ENCODE_POINTS_PER_PASS // max(1, sdf.shape[1]))
        handles, styles = [], []
        for b0 in range(0, sdf.shape[0], chunk):
            part = sdf[b0 : b0 + chunk]
            out = module.encode(_cloud(pos, part))
            handles.append(out["handles"].float())
            styles.append(out["style"].float())
        return torch.cat(handles), torch.cat(styles)


def _cloud(positions: torch.Tensor, sdf: torch.Tensor) -> torch.Tensor:
    """positions (n, 3), sdf (B, n) -> the 4D clouds (B, n, 4) the encoders read."""
    return torch.cat([positions.unsqueeze(0).expand(sdf.shape[0], -1, -1), sdf.unsqueeze(-1)], dim=-1)


def fit_handles(
    module: torch.nn.Module,
    positions: torch.Tensor,
    sdf: torch.Tensor,
    handles: torch.Tensor,
    style: torch.Tensor,
    steps: int,
    lr: float = FIT_LR,
    points: int = FIT_POINTS,
) -> torch.Tensor:
    """An inference-time option beyond the paper's projection: handles (B, k, 3) moved for `steps` Adam steps so
    that the decoder with `style` (B, S) fits the `points` samples of sdf (B, n) at positions (n, 3) nearest the
    surface (`fit_latent`, the style held) -> fitted handles (B, k, 3) on the module's device. The fit's exact
    answer for a decoded latent is the latent's own handles, so a re-projection with it keeps whatever the
    decoder draws; measures of what the encoders learned never use it."""
    with inference_mode(module):
        device = module_device(module)
        cloud = _cloud(positions.to(device, torch.float32), sdf.to(device, torch.float32))
        if points < cloud.shape[1]:
            near = cloud[..., 3].abs().topk(int(points), dim=1, largest=False).indices
            cloud = torch.gather(cloud, 1, near.unsqueeze(-1).expand(-1, -1, 4))
        fitted, _ = module.fit_latent(
            cloud,
            handles.to(device, torch.float32),
            style.to(device, torch.float32),
            int(steps),
            float(lr),
            fit_style=False,
        )
        return fitted


def encode_cloud(module: torch.nn.Module, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """cloud (B, N, 4) -> handles (B, k, 3), style (B, S)."""
    with inference_mode(module):
        out = module.encode(cloud.to(module_device(module), torch.float32))
        return out["handles"].float(), out["style"].float()


def decode_batch(
    module: torch.nn.Module, handles: torch.Tensor, style: torch.Tensor, xyz: torch.Tensor | np.ndarray
) -> torch.Tensor:
    """handles (B, k, 3), style (B, S), xyz (N, 3) shared by all latents -> sdf (B, N) on the module's device.

    The latent part of the decoder is computed once per latent (decoder_cache) and points go in large
    chunks; latents are chunked so that one pass holds at most MAX_POINTS_PER_PASS points.
    """
    with inference_mode(module):
        dev = module_device(module)
        handles = handles.to(dev, torch.float32)
        style = style.to(dev, torch.float32)
        xyz = torch.as_tensor(np.asarray(xyz, dtype=np.float32) if isinstance(xyz, np.ndarray) else xyz)
        xyz = xyz.to(dev, torch.float32)
        b_total, n_total = handles.shape[0], xyz.shape[0]
        out = torch.empty(b_total, n_total, device=dev)
        b_chunk = max(1, min(b_total, MAX_POINTS_PER_PASS // max(1, n_total)))
        for b0 in range(0, b_total, b_chunk):
            b1 = min(b_total, b0 + b_chunk)
            cache = module.decoder_cache(handles[b0:b1], style[b0:b1])
            n_chunk = max(1, MAX_POINTS_PER_PASS // (b1 - b0))
            for n0 in range(0, n_total, n_chunk):
                n1 = min(n_total, n0 + n_chunk)
                pts = xyz[n0:n1].unsqueeze(0).expand(b1 - b0, -1, -1)
                out[b0:b1, n0:n1] = module.decode_cached(cache, pts).float()
        return out


def sdf_function(module: torch.nn.Module, latent: Latent) -> Callable[[np.ndarray], np.ndarray]:
    """A numpy SDF callable (N, 3) -> (N,) for the latent, with the decoder cache built once."""
    with inference_mode(module):
        device = module_device(module)
        cache = module.decoder_cache(latent.handles[None].to(device), latent.style[None].to(device))

    def sdf_fn(points: np.ndarray) -> np.ndarray:
        with inference_mode(module):
            pts = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)).to(device)
            out = np.empty(len(pts), dtype=np.float32)
            for n0 in range(0, len(pts), MAX_POINTS_PER_PASS):
                chunk = pts[n0 : n0 + MAX_POINTS_PER_PASS][None]
                out[n0 : n0 + len(chunk[0])] = module.decode_cached(cache, chunk)[0].float().cpu().numpy()
            return out

    return sdf_fn
