"""Export marching-cubes meshes of fixed validation shapes (PLY + rendered PNG with handles), log to wandb.

The PLY files keep every face; the copy logged to wandb (a GLB per shape) is decimated to `max_faces`
(MeshLab quadric edge collapse, `geometry.meshlab`), so a paper-resolution mesh (~10^6 faces at 200^3)
does not become a many-megabyte object in every logged epoch of the dashboard."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from callbacks.base import PeriodicEditorCallback
from geometry.io import atomic_export_mesh
from geometry.meshlab import decimate_mesh
from geometry.render import render_mesh, save_png


@dataclass(eq=False, kw_only=True)
class MeshExport(PeriodicEditorCallback):
    """Every N epochs and at the end: `<out_dir>/epoch_XXXX/<shape>.ply` and `.png` for `n_shapes` validation
    shapes; the wandb copies have at most `max_faces` faces (0: every face)."""

    name = "mesh_export"

    out_dir: str = field()  # required here (a bare annotation would keep the base's default None)
    resolution: int = 96
    level: float = 0.0
    max_faces: int = 20000

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.max_faces < 0:
            raise ValueError(f"max_faces must be >= 0 (0: every face), got {self.max_faces}")

    def wandb_mesh(self, mesh):
        """The copy of an exported mesh that goes to wandb: at most `max_faces` faces."""
        return decimate_mesh(mesh, self.max_faces) if self.max_faces else mesh

    def measure(self, trainer, pl_module, editor, shape_ids: list[str], final: bool) -> dict[str, Any]:
        folder = Path(self.out_dir) / ("final" if final else f"epoch_{trainer.current_epoch:04d}")
        written, empty, logged = [], 0, {}
        for shape_id in shape_ids:
            latent = editor.encode(shape_id)
            mesh = editor.decode_mesh(latent, resolution=self.resolution, level=self.level)
            if len(mesh.faces) == 0:
                empty += 1
                continue
            name = str(shape_id).replace("/", "_")
            ply = folder / f"{name}.ply"
            atomic_export_mesh(mesh, ply)
            image = render_mesh(mesh, latent.handles.detach().cpu().numpy())
            png = folder / f"{name}.png"
            save_png(image, png)
            written.append(str(ply))
            logged[name] = (mesh, image)
        self._log_media(trainer, logged)
        return {"mesh/exported": len(written), "mesh/empty": empty, "mesh/files": written}

    def _log_media(self, trainer, logged: dict) -> None:
        from lightning.pytorch.loggers import WandbLogger

        wandb_loggers = [lg for lg in trainer.loggers if isinstance(lg, WandbLogger)]
        if not logged or not wandb_loggers:
            return
        import wandb

        logger = wandb_loggers[0]
        payload = {}
        for name, (mesh, image) in logged.items():
            glb = Path(self.out_dir) / "_wandb" / f"{name}.glb"
            atomic_export_mesh(self.wandb_mesh(mesh), glb)
            payload[f"mesh/{name}"] = wandb.Object3D(str(glb))
            payload[f"render/{name}"] = wandb.Image(np.asarray(image))
        logger.experiment.log({**payload, "trainer/global_step": trainer.global_step})
