"""Helpers for the network tests: synthetic SDF batches from analytic shapes (spheres and boxes of varied sizes)."""

import numpy as np
import torch


def sphere_sdf(p: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    return np.linalg.norm(p - c, axis=-1) - r


def box_sdf(p: np.ndarray, c: np.ndarray, h: np.ndarray) -> np.ndarray:
    q = np.abs(p - c) - h
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def sphere_surface(rng: np.random.Generator, n: int, c: np.ndarray, r: float) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return c + r * v / np.linalg.norm(v, axis=1, keepdims=True)


def box_surface(rng: np.random.Generator, n: int, c: np.ndarray, h: np.ndarray) -> np.ndarray:
    # faces weighted by area: pick an axis pair by area, a sign, then a uniform point on that face
    areas = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    pts = rng.uniform(-1.0, 1.0, size=(n, 3)) * h
    sign = rng.choice([-1.0, 1.0], size=n)
    pts[np.arange(n), axis] = sign * h[axis]
    return c + pts


def make_shapes(n_shapes: int, n_uniform: int, n_near: int, n_surface: int, seed: int = 0) -> list[dict]:
    """Alternating spheres and boxes of varied sizes (centred near the origin) as batch items:
    `uniform (Nu, 4)` at positions SHARED by all shapes, `near (Ng, 4)`, `surface (Ns, 3)`, `index`."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1.1, 1.1, size=(n_uniform, 3))
    items = []
    for i in range(n_shapes):
        c = rng.uniform(-0.15, 0.15, size=3)
        if i % 2 == 0:
            r = 0.3 + 0.5 * rng.uniform()

            def sdf(p, c=c, r=r):
                return sphere_sdf(p, c, r)

            surf = sphere_surface(rng, n_surface + n_near, c, r)
        else:
            h = rng.uniform(0.2, 0.7, size=3)

            def sdf(p, c=c, h=h):
                return box_sdf(p, c, h)

            surf = box_surface(rng, n_surface + n_near, c, h)
        near_p = surf[n_surface:] + rng.normal(scale=0.05, size=(n_near, 3))
        items.append(
            {
                "index": torch.tensor(i, dtype=torch.long),
                "uniform": torch.from_numpy(np.c_[positions, sdf(positions)].astype(np.float32)),
                "near": torch.from_numpy(np.c_[near_p, sdf(near_p)].astype(np.float32)),
                "surface": torch.from_numpy(surf[:n_surface].astype(np.float32)),
            }
        )
    return items


def collate(items: list[dict]) -> dict:
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def with_corner_handles(items: list[dict]) -> list[dict]:
    """Copies of the items with `handles (8, 3)`: the corners of each shape's surface bounding box
    (consistent across shapes, like canonical handles)."""
    import itertools

    signs = torch.tensor(list(itertools.product([0.0, 1.0], repeat=3)))
    out = []
    for it in items:
        lo, hi = it["surface"].amin(0), it["surface"].amax(0)
        out.append({**it, "handles": lo + signs * (hi - lo)})
    return out


def fit(
    module, items: list[dict], max_steps: int, batch_size: int | None = None, shuffle: bool = False, **trainer_kwargs
):
    """A real Lightning fit on a tiny in-memory DataLoader; returns the Trainer."""
    import lightning as L
    from torch.utils.data import DataLoader

    trainer = L.Trainer(
        max_steps=max_steps,
        logger=False,
        enable_checkpointing=False,
        accelerator="cpu",
        enable_progress_bar=False,
        enable_model_summary=False,
        **trainer_kwargs,
    )
    loader = DataLoader(items, batch_size=batch_size or len(items), collate_fn=collate, shuffle=shuffle)
    trainer.fit(module, loader)
    return trainer
