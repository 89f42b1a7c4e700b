"""Ray-cast rendering of posed parts: one camera ray per pixel, for a batch of images at once.

Each part is one ``wp.Mesh`` in its assembled-state coordinates, built once. An image gives each
part a pose (part -> world); a pixel's ray is mapped into every visible part's frame by the
inverse pose and cast with ``wp.mesh_query_ray``, bounded by the nearest hit so far, so the
nearest surface over all parts wins. It is shaded Lambert plus ambient from one directional key
light, times the (image, part) colour. No OpenGL, no display: the same kernel runs on the CPU
and on CUDA.

Pixel (row, col) of a ``width`` x ``height`` image looks through its centre: normalised device
coordinates ``x = 2 (col + 0.5) / width - 1`` (right) and ``y = 1 - 2 (row + 0.5) / height`` (up).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from .sdf import launch_split

wp.set_module_options({"enable_backward": False})

FAR = wp.constant(1.0e30)
"""Ray length bound [unit]: farther than any scene, so only a real hit ends a ray."""
NO_PART = wp.constant(-1)
"""Part index of a pixel whose ray hits no visible part (background)."""


@dataclass(frozen=True)
class Camera:
    """A pinhole (perspective) or orthographic camera. Lengths are world units.

    The image's vertical axis is ``up`` made orthogonal to the view direction; the horizontal
    field of view follows from the image's aspect ratio.
    """

    eye: tuple[float, float, float]
    """Position of the pinhole (perspective), or the centre of the image plane (orthographic)."""
    target: tuple[float, float, float]
    """A point on the optical axis; the view direction is ``target - eye``."""
    up: tuple[float, float, float]
    """Approximate upward direction of the image; must not be parallel to the view direction."""
    fov_deg: float
    """Vertical field of view of the perspective camera [deg] (unused when orthographic)."""
    ortho_height: float | None = None
    """Full image height of an orthographic view [unit]; None for a perspective camera."""

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward): three orthonormal (3,) float64 world directions."""
        forward = np.asarray(self.target, np.float64) - np.asarray(self.eye, np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, np.float64))
        norm = np.linalg.norm(right)
        if not np.isfinite(norm) or norm == 0.0:
            raise ValueError(f"camera up {self.up} is parallel to the view direction {forward.tolist()}")
        right /= norm
        return right, np.cross(right, forward), forward

    def half_extent(self, width: int, height: int) -> tuple[float, float]:
        """Half width and half height of the image at unit depth (perspective) [-], or of the
        image plane (orthographic) [unit]."""
        if self.ortho_height is not None:
            half_h = 0.5 * self.ortho_height
        else:
            half_h = math.tan(0.5 * math.radians(self.fov_deg))
        return half_h * width / height, half_h

    def project(self, points: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Image positions of world points, the inverse of the kernel's ray generation.

        Args:
            points: (N, 3) world positions [unit].
            width, height: image size [px].
        Returns:
            (N, 2) float64 (column, row) [px], where pixel (r, c) covers [c, c + 1) x [r, r + 1);
            and (N,) float64 depth along the view direction from the eye [unit] (a point with
            depth <= 0 is behind a perspective camera and its position is meaningless).
        """
        right, up, forward = self.basis()
        rel = np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(self.eye, np.float64)
        depth = rel @ forward
        half_w, half_h = self.half_extent(width, height)
        scale = np.ones_like(depth) if self.ortho_height is not None else np.where(depth > 0.0, depth, np.nan)
        x = (rel @ right) / (scale * half_w)
        y = (rel @ up) / (scale * half_h)
        return np.stack([(x + 1.0) * 0.5 * width, (1.0 - y) * 0.5 * height], axis=1), depth


@wp.struct
class CameraRays:
    """Kernel payload of a ``Camera`` for one image size (see ``camera_rays``)."""

    eye: wp.vec3
    right: wp.vec3
    up: wp.vec3
    forward: wp.vec3
    half_width: float
    half_height: float
    orthographic: int


def camera_rays(camera: Camera, width: int, height: int) -> CameraRays:
    """The kernel payload of ``camera`` for a ``width`` x ``height`` [px] image."""
    right, up, forward = camera.basis()
    half_w, half_h = camera.half_extent(width, height)
    rays = CameraRays()
    rays.eye = wp.vec3(*np.asarray(camera.eye, np.float32))
    rays.right = wp.vec3(*right.astype(np.float32))
    rays.up = wp.vec3(*up.astype(np.float32))
    rays.forward = wp.vec3(*forward.astype(np.float32))
    rays.half_width = float(half_w)
    rays.half_height = float(half_h)
    rays.orthographic = int(camera.ortho_height is not None)
    return rays


@wp.kernel
def render_kernel(
    # Model:
    mesh_ids: wp.array(dtype=wp.uint64),
    camera: CameraRays,
    width: int,
    height: int,
    light_dir: wp.vec3,
    ambient: float,
    diffuse: float,
    background: wp.vec3,
    # Data in:
    world_to_part: wp.array2d(dtype=wp.mat44),
    part_color: wp.array2d(dtype=wp.vec3),
    part_visible: wp.array2d(dtype=wp.int32),
    first: int,
    # Data out:
    rgb_out: wp.array(dtype=wp.vec3),
    part_out: wp.array(dtype=wp.int32),
):
    """Shade pixels first .. first + dim - 1 of the flattened (image, row, col) batch. Launch with
    dim = pixels (from pixel ``first``)."""
    tid = wp.tid() + first
    col = tid % width
    row = (tid // width) % height
    image = tid // (width * height)
    x = 2.0 * (float(col) + 0.5) / float(width) - 1.0
    y = 1.0 - 2.0 * (float(row) + 0.5) / float(height)
    offset = x * camera.half_width * camera.right + y * camera.half_height * camera.up
    origin = camera.eye
    direction = wp.normalize(camera.forward + offset)
    if camera.orthographic != 0:
        origin = camera.eye + offset
        direction = camera.forward

    best_t = FAR
    best_part = NO_PART
    best_normal = wp.vec3(0.0)
    for part in range(mesh_ids.shape[0]):
        if part_visible[image, part] == 0:
            continue
        inv = world_to_part[image, part]
        # an affine map keeps the ray's parameter: the hit at t in the part frame is
        # origin + t * direction in the world, so t compares across parts
        hit = wp.mesh_query_ray(mesh_ids[part], wp.transform_point(inv, origin), wp.transform_vector(inv, direction),
                                best_t)
        if hit.result:
            best_t = hit.t
            best_part = part
            # a normal maps by the inverse transpose of the pose: the transpose of world_to_part
            best_normal = wp.transform_vector(wp.transpose(inv), hit.normal)

    part_out[tid] = best_part
    if best_part == NO_PART:
        rgb_out[tid] = background
        return
    n = wp.normalize(best_normal)
    # two-sided: back faces (open meshes, inside views) are lit like the side facing the camera
    if wp.dot(n, direction) > 0.0:
        n = -n
    shade = ambient + diffuse * wp.max(wp.dot(n, light_dir), 0.0)
    rgb_out[tid] = shade * part_color[image, best_part]


def render(
    meshes: Sequence[wp.Mesh],
    poses: np.ndarray,
    colors: np.ndarray,
    camera: Camera,
    width: int,
    height: int,
    *,
    visible: np.ndarray | None,
    light: Sequence[float],
    ambient: float,
    diffuse: float,
    background: Sequence[float],
    device: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a batch of images of posed parts in one pass over all their pixels.

    Args:
        meshes: nparts meshes, each in its part's assembled-state coordinates, on ``device``.
        poses: (nimage, nparts, 4, 4) invertible transforms, part coordinates -> world [unit].
        colors: (nimage, nparts, 3) or (nparts, 3) RGB in [0, 1] of each part in each image.
        camera: the view, shared by all images.
        width, height: image size [px].
        visible: (nimage, nparts) bool, False hides the part in that image; None shows all.
        light: (3,) direction towards the key light in the camera frame (right, up, towards the
            viewer); need not be unit. Shading is ``ambient + diffuse * max(n . light, 0)``.
        ambient, diffuse: light weights [-]; their sum is the brightness of a face lit head-on.
        background: (3,) RGB in [0, 1] of pixels that hit no part.
        device: Warp device of the meshes and the launch.
    Returns:
        rgb: (nimage, height, width, 3) float32 in [0, 1];
        part_index: (nimage, height, width) int32, index into ``meshes`` of the part seen at the
        pixel, or -1 for the background.
    """
    poses = np.asarray(poses, np.float64)
    nimage, nparts = poses.shape[:2]
    if poses.shape != (nimage, nparts, 4, 4) or nparts != len(meshes):
        raise ValueError(f"poses must have shape (nimage, {len(meshes)}, 4, 4), got {poses.shape}")
    colors = np.broadcast_to(np.asarray(colors, np.float32), (nimage, nparts, 3))
    shown = np.ones((nimage, nparts), bool) if visible is None else np.asarray(visible, bool)
    if shown.shape != (nimage, nparts):
        raise ValueError(f"visible must have shape ({nimage}, {nparts}), got {shown.shape}")
    right, up, forward = camera.basis()
    light_world = np.asarray(light, np.float64) @ np.stack([right, up, -forward])
    light_world /= np.linalg.norm(light_world)

    npixel = nimage * height * width
    rgb = wp.empty(npixel, dtype=wp.vec3, device=device)
    part_index = wp.empty(npixel, dtype=wp.int32, device=device)
    if npixel:
        inputs = [
            wp.array([m.id for m in meshes], dtype=wp.uint64, device=device),
            camera_rays(camera, width, height), int(width), int(height),
            wp.vec3(*light_world.astype(np.float32)), float(ambient), float(diffuse),
            wp.vec3(*np.asarray(background, np.float32)),
            wp.array(np.linalg.inv(poses).astype(np.float32), dtype=wp.mat44, device=device),
            wp.array(np.ascontiguousarray(colors), dtype=wp.vec3, device=device),
            wp.array(shown.astype(np.int32), dtype=wp.int32, device=device),
        ]
        launch_split(render_kernel, npixel, inputs, (rgb, part_index), device)
    return (rgb.numpy().reshape(nimage, height, width, 3),
            part_index.numpy().reshape(nimage, height, width))


__all__ = ["Camera", "CameraRays", "camera_rays", "render", "render_kernel"]
