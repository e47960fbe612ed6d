"""Headless mesh rendering: a vectorised numpy z-buffer rasteriser with flat Lambert shading.

No display, OpenGL or matplotlib figure is needed, so it runs in workers, CI and callbacks. Handles
are drawn on top as red dots labelled with their index (Pillow, which matplotlib already requires).

Camera (z up, orthographic): ``elev``/``azim`` in degrees as in matplotlib; the camera sits in
direction ``(cos e cos a, cos e sin a, sin e)`` from the origin and looks at it.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw, ImageFont

from geometry.io import atomic_write_bytes

__all__ = ["render_mesh", "save_png", "camera_basis", "project_points"]

# Candidate (face, pixel) pairs rasterised per chunk; bounds the temporaries (~100 B per pair).
_PAIRS_PER_CHUNK = 2_000_000
_AMBIENT = 0.28
_DIFFUSE = 0.72


def camera_basis(elev: float, azim: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit (3,) vectors (right, up, toward_camera) of the orthographic camera."""
    e, a = np.deg2rad(float(elev)), np.deg2rad(float(azim))
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    up = np.cross(toward, right)
    return right, up / np.linalg.norm(up), toward


def project_points(points: np.ndarray, elev: float, azim: float) -> tuple[np.ndarray, np.ndarray]:
    """Screen coordinates (N, 2) (x right, y up, world units) and depth (N,) (larger = nearer)."""
    right, up, toward = camera_basis(elev, azim)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return np.stack((pts @ right, pts @ up), axis=1), pts @ toward


def _rasterise(screen: np.ndarray, depth: np.ndarray, faces: np.ndarray, size: int) -> np.ndarray:
    """Index of the nearest face per pixel, (size*size,) int64 with -1 for background.

    Args:
        screen: (V, 2) vertex positions in pixel units (x right, y down; pixel centres at +0.5).
        depth: (V,) vertex depth, larger = nearer.
        faces: (F, 3) vertex indices.
    """
    zbuf = np.full(size * size, -np.inf)
    fbuf = np.full(size * size, -1, dtype=np.int64)
    if faces.shape[0] == 0:
        return fbuf
    tri = screen[faces]  # (F, 3, 2)
    tz = depth[faces]  # (F, 3)
    x0, y0 = tri[:, 0, 0], tri[:, 0, 1]
    e1x, e1y = tri[:, 1, 0] - x0, tri[:, 1, 1] - y0
    e2x, e2y = tri[:, 2, 0] - x0, tri[:, 2, 1] - y0
    area2 = e1x * e2y - e2x * e1y
    xmin = np.clip(np.ceil(tri[:, :, 0].min(axis=1) - 0.5), 0, size - 1).astype(np.int64)
    xmax = np.clip(np.floor(tri[:, :, 0].max(axis=1) - 0.5), 0, size - 1).astype(np.int64)
    ymin = np.clip(np.ceil(tri[:, :, 1].min(axis=1) - 0.5), 0, size - 1).astype(np.int64)
    ymax = np.clip(np.floor(tri[:, :, 1].max(axis=1) - 0.5), 0, size - 1).astype(np.int64)
    on_screen = (
        (np.abs(area2) > 1e-12)
        & (tri[:, :, 0].max(axis=1) >= 0.5)
        & (tri[:, :, 0].min(axis=1) <= size - 0.5)
        & (tri[:, :, 1].max(axis=1) >= 0.5)
        & (tri[:, :, 1].min(axis=1) <= size - 0.5)
        & (xmax >= xmin)
        & (ymax >= ymin)
    )
    ids = np.flatnonzero(on_screen)
    if ids.size == 0:
        return fbuf
    width = xmax[ids] - xmin[ids] + 1
    counts = width * (ymax[ids] - ymin[ids] + 1)
    cumulative = np.cumsum(counts)
    start = 0
    while start < ids.size:
        # Faces [start, stop) hold at most _PAIRS_PER_CHUNK candidate pixels (at least one face).
        done = cumulative[start - 1] if start else 0
        stop = max(int(np.searchsorted(cumulative, done + _PAIRS_PER_CHUNK, side="right")), start + 1)
        f = ids[start:stop]
        c = counts[start:stop]
        w = width[start:stop]
        face = np.repeat(f, c)
        local = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        wr = np.repeat(w, c)
        px = xmin[face] + local % wr
        py = ymin[face] + local // wr
        dx = px + 0.5 - x0[face]
        dy = py + 0.5 - y0[face]
        inv = 1.0 / area2[face]
        l1 = (dx * e2y[face] - e2x[face] * dy) * inv
        l2 = (e1x[face] * dy - dx * e1y[face]) * inv
        l0 = 1.0 - l1 - l2
        inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
        face, px, py = face[inside], px[inside], py[inside]
        z = l0[inside] * tz[face, 0] + l1[inside] * tz[face, 1] + l2[inside] * tz[face, 2]
        pix = py * size + px
        np.maximum.at(zbuf, pix, z)
        winner = z >= zbuf[pix]
        fbuf[pix[winner]] = face[winner]
        start = stop
    return fbuf


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=max(10, size // 36))
    except (TypeError, OSError, ImportError):  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


def render_mesh(
    mesh: trimesh.Trimesh | None,
    handles: np.ndarray | None = None,
    size: int = 512,
    elev: float = 25.0,
    azim: float = -60.0,
    *,
    extent: float | None = None,
    color: tuple[float, float, float] = (0.62, 0.70, 0.84),
    background: tuple[int, int, int] = (255, 255, 255),
) -> np.ndarray:
    """Shaded orthographic render of a mesh, with optional labelled handle dots.

    Args:
        mesh: triangle mesh (may be empty or None: only the handles are drawn).
        handles: (k, 3) handle positions, drawn as red dots labelled 0..k-1 on top of the mesh.
        size: image height and width in pixels.
        elev, azim: camera elevation and azimuth in degrees (z up).
        extent: half-width of the view in world units, centred on the origin; None fits the mesh
            and handles. A fixed extent keeps renders of several shapes comparable.
        color: RGB in [0, 1] of the surface.
        background: RGB 0..255 of the background.

    Returns:
        (size, size, 3) uint8 image.
    """
    if isinstance(size, bool) or int(size) != size or not 16 <= int(size) <= 8192:
        raise ValueError(f"size must be an integer in [16, 8192], got {size!r}")
    size = int(size)
    if extent is not None and (not np.isfinite(extent) or extent <= 0):
        raise ValueError(f"extent must be a positive number or None, got {extent}")
    vertices = np.zeros((0, 3))
    faces = np.zeros((0, 3), dtype=np.int64)
    if mesh is not None:
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"mesh must be a trimesh.Trimesh or None, got {type(mesh).__name__}")
        vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    handle_pts = np.zeros((0, 3))
    if handles is not None:
        handle_pts = np.asarray(handles, dtype=np.float64)
        if handle_pts.ndim != 2 or handle_pts.shape[1] != 3:
            raise ValueError(f"handles must have shape (k, 3), got {handle_pts.shape}")
        if not np.all(np.isfinite(handle_pts)):
            raise ValueError("handles contain NaN or inf coordinates")

    screen_v, depth_v = project_points(vertices, elev, azim)
    screen_h, _ = project_points(handle_pts, elev, azim)
    if extent is None:
        used = np.unique(faces) if faces.size else np.zeros(0, dtype=np.int64)
        framed = np.concatenate((screen_v[used], screen_h), axis=0)
        if framed.shape[0] == 0:
            centre, half = np.zeros(2), 1.1
        else:
            lo, hi = framed.min(axis=0), framed.max(axis=0)
            centre = 0.5 * (lo + hi)
            # Margin so that handle dots and labels at the silhouette stay inside the frame.
            half = max(0.5 * float((hi - lo).max()) * (1.15 if handle_pts.shape[0] else 1.06), 1e-6)
    else:
        centre, half = np.zeros(2), float(extent)
    scale = 0.5 * size / half

    def to_pixels(screen: np.ndarray) -> np.ndarray:
        return np.stack(
            ((screen[:, 0] - centre[0]) * scale + 0.5 * size, 0.5 * size - (screen[:, 1] - centre[1]) * scale), axis=1
        )

    image = np.empty((size * size, 3), dtype=np.uint8)
    image[:] = np.asarray(background, dtype=np.uint8)
    if faces.shape[0]:
        fbuf = _rasterise(to_pixels(screen_v), depth_v, faces, size)
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
        right, up, toward = camera_basis(elev, azim)
        light = toward + 0.45 * up - 0.3 * right
        light /= np.linalg.norm(light)
        # Two-sided: meshes from learned SDFs or scans are not reliably oriented.
        shade = _AMBIENT + _DIFFUSE * np.abs(normals @ light)
        rgb = np.clip(np.asarray(color, dtype=np.float64)[None, :] * shade[:, None] * 255.0, 0, 255).astype(np.uint8)
        covered = fbuf >= 0
        image[covered] = rgb[fbuf[covered]]
    image = image.reshape(size, size, 3)

    if handle_pts.shape[0]:
        canvas = Image.fromarray(image)
        draw = ImageDraw.Draw(canvas)
        font = _font(size)
        radius = max(3.0, size / 110.0)
        for index, (x, y) in enumerate(to_pixels(screen_h)):
            draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=(220, 20, 20), outline=(90, 0, 0))
            draw.text((x + radius + 1, y - radius - 1), str(index), fill=(150, 0, 0), font=font)
        image = np.asarray(canvas, dtype=np.uint8).copy()
    return image


def save_png(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Write an (H, W, 3) or (H, W, 4) uint8 image as PNG, atomically. Returns the path."""
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] not in (3, 4) or array.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3|4) uint8, got shape {array.shape} dtype {array.dtype}")
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return atomic_write_bytes(path, buffer.getvalue())
