"""The drone's forward camera, rendered by PyBullet's TinyRenderer (CPU, no display).

The camera sits ``forward_offset_m`` ahead of the drone's centre, looks along the drone's
yaw with zero pitch and roll (a gimbal-stabilised view), and returns RGB plus a metric
z-depth image. Depth is the simulator's privileged ground truth (the QoN reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p

from sitl_bridge.road import DASH_M, LINE_INSET_M, LINE_W_M, Road
from sitl_bridge.world import CLIFF_OFFSET_M, WorldSpec


@dataclass(frozen=True)
class CameraConfig:
    """Pixels, horizontal field of view (deg), clip planes (m), mount offset (m), rate (Hz)."""

    width: int = 200
    height: int = 200
    hfov_deg: float = 90.0
    near_m: float = 0.05
    far_m: float = 100.0
    forward_offset_m: float = 0.15
    rate_hz: float = 10.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if self.near_m <= 0.0 or self.near_m >= self.far_m:
            raise ValueError(f"need 0 < near_m < far_m, got {self.near_m}, {self.far_m}")
        if self.rate_hz <= 0.0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view (deg) giving ``hfov_deg`` across at this aspect ratio."""
        aspect = self.width / self.height
        return math.degrees(2.0 * math.atan(math.tan(math.radians(self.hfov_deg) / 2.0) / aspect))


@dataclass(frozen=True)
class Frame:
    """One capture: ``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32 metric z-depth
    (along the optical axis from the camera plane), clipped to ``far_m``; ``t_capture_s``
    on the simulation clock."""

    seq: int
    t_capture_s: float
    rgb: np.ndarray
    depth_m: np.ndarray


def zbuffer_to_metres(zbuf: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """OpenGL depth-buffer values in [0, 1] to metric z-depth (m):
    ``far * near / (far - (far - near) * zbuf)``; 0 -> near, 1 -> far."""
    z = np.asarray(zbuf, dtype=np.float64)
    return far_m * near_m / (far_m - (far_m - near_m) * z)


def camera_eye(
    position_world: tuple[float, float, float], yaw_world_rad: float, forward_offset_m: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Eye position and unit viewing direction (world frame) of the forward camera."""
    fx, fy = math.cos(yaw_world_rad), math.sin(yaw_world_rad)
    x, y, z = position_world
    return (x + forward_offset_m * fx, y + forward_offset_m * fy, z), (fx, fy, 0.0)


# Palette (RGB 0-255); the texture holds one block per colour, sampled at block centres.
PALETTE = {
    "asphalt": (72, 72, 78),
    "line": (238, 238, 228),
    "sea": (28, 92, 186),
    "cliff": (128, 86, 52),
    "grass": (84, 150, 62),
}
SKY_RGB = (178, 206, 235)
_MIN_EYE_HEIGHT_M = 0.05  # a landed drone's camera still sits a little above the ground


@dataclass(frozen=True)
class GroundMap:
    """The flat ground (z = 0) as a top-down label raster. ``labels[row, col]`` indexes
    ``palette`` (K, 3) RGB uint8; cell (0, 0) is centred on world ``origin_xy`` (m), rows
    run along +y, columns along +x, ``resolution_m`` per cell. Outside the raster the
    ground has label 0."""

    labels: np.ndarray
    origin_xy: tuple[float, float]
    resolution_m: float
    palette: np.ndarray


class ForwardCamera:
    """Renders the forward camera in one PyBullet client.

    With a :class:`GroundMap`, the flat ground is not drawn by TinyRenderer (which pays
    ~0.15 us per covered pixel, and the ground covers half the frame) but intersected
    analytically: with zero pitch and roll each pixel below the horizon meets z = 0 at a
    z-depth of eye height / ray slope, so its depth is exact and its colour is one raster
    lookup. It is then z-tested against TinyRenderer's depth, so objects still occlude it.
    """

    def __init__(
        self, client_id: int, config: CameraConfig | None = None, ground: GroundMap | None = None
    ) -> None:
        self.client_id = client_id
        self.config = config or CameraConfig()
        self.ground = ground
        c = self.config
        # Pixel-centre ray slopes: right (a, per column) and down (b, per row) per unit of
        # forward distance; pybullet's image has row 0 at the top.
        f_x = (c.width / 2.0) / math.tan(math.radians(c.hfov_deg) / 2.0)
        f_y = (c.height / 2.0) / math.tan(math.radians(c.vfov_deg) / 2.0)
        self._ray_a = ((np.arange(c.width) + 0.5 - c.width / 2.0) / f_x)[None, :]
        b = (np.arange(c.height) + 0.5 - c.height / 2.0) / f_y
        self._ground_row0 = int(np.argmax(b > 0.0))  # first row below the horizon
        self._ray_b = b[self._ground_row0 :, None]
        # computeProjectionMatrixFOV takes the vertical FOV; ours is specified horizontally.
        self._projection = p.computeProjectionMatrixFOV(
            fov=c.vfov_deg,
            aspect=c.width / c.height,
            nearVal=c.near_m,
            farVal=c.far_m,
            physicsClientId=client_id,
        )
        self._seq = 0
        self._sky = np.empty((c.height, c.width, 3), dtype=np.uint8)
        self._sky[:] = SKY_RGB
        self._palette_src: np.ndarray | None = None
        self._palette_words = np.zeros(0, dtype=np.uint32)

    def reserve_seq(self) -> int:
        """The next frame number, taken now for a frame rendered later (``render(seq=)``)."""
        self._seq += 1
        return self._seq - 1

    def render(
        self,
        position_world: tuple[float, float, float],
        yaw_world_rad: float,
        t_s: float,
        seq: int | None = None,
    ) -> Frame:
        """Render from the drone's centre ``position_world`` (m) and yaw (rad, world);
        ``seq``: a number from :meth:`reserve_seq` (default: the next one)."""
        c = self.config
        eye, fwd = camera_eye(position_world, yaw_world_rad, c.forward_offset_m)
        target = (eye[0] + fwd[0], eye[1] + fwd[1], eye[2])
        view = p.computeViewMatrix(eye, target, (0.0, 0.0, 1.0), physicsClientId=self.client_id)
        _, _, rgba, zbuf, _ = p.getCameraImage(
            c.width,
            c.height,
            viewMatrix=view,
            projectionMatrix=self._projection,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client_id,
        )
        rgb, depth_m = self._buffers(rgba, zbuf)
        if self.ground is not None:
            self._composite_ground(rgb, depth_m, eye, yaw_world_rad)
        return Frame(self.reserve_seq() if seq is None else seq, float(t_s), rgb, depth_m)

    def _buffers(self, rgba: np.ndarray, zbuf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TinyRenderer's RGBA and z-buffer -> (H, W, 3) uint8 RGB and float32 metric depth
        clipped to far_m (computed in float64, as :func:`zbuffer_to_metres`)."""
        c = self.config
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)
        rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)  # one pass, not a strided numpy copy
        z = np.asarray(zbuf, dtype=np.float64).reshape(c.height, c.width)
        # far * near / (far - (far - near) * z), in place: the same operations in the same
        # order as zbuffer_to_metres, so the same float64 values.
        np.multiply(z, c.far_m - c.near_m, out=z)
        np.subtract(c.far_m, z, out=z)
        np.divide(c.far_m * c.near_m, z, out=z)
        np.minimum(z, c.far_m, out=z)
        return rgb, z.astype(np.float32)

    def _composite_ground(
        self,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        eye: tuple[float, float, float],
        yaw_world_rad: float,
    ) -> None:
        """Write ground pixels nearer than what TinyRenderer drew (in place).

        Gathers and masked copies instead of boolean-mask indexing (about 3x cheaper); the
        float64 ray arithmetic is the same operations in the same order as before, so the
        image and the depth are the same to the bit."""
        g, c = self.ground, self.config
        assert g is not None
        z = max(eye[2], _MIN_EYE_HEIGHT_M) / self._ray_b  # (rows, 1) z-depth of the ground
        cy, sy = math.cos(yaw_world_rad), math.sin(yaw_world_rad)
        # Ground point = eye + z * (forward + a * right), right = (sin yaw, -cos yaw).
        gx = z * (cy + self._ray_a * sy)
        gx += eye[0]
        gy = z * (sy - self._ray_a * cy)
        gy += eye[1]
        gx -= g.origin_xy[0]
        gx /= g.resolution_m
        gy -= g.origin_xy[1]
        gy /= g.resolution_m
        col = np.rint(gx, out=gx).astype(np.intp)
        row = np.rint(gy, out=gy).astype(np.intp)
        rows, cols = g.labels.shape
        # Unsigned views turn negative indices huge: one compare per bound pair.
        inside = row.view(np.uintp) < rows
        inside &= col.view(np.uintp) < cols
        row *= cols
        row += col
        row *= inside  # outside cells read cell 0, then get label 0 below
        label = g.labels.ravel().take(row)
        label *= inside
        # Colours: one 4-byte gather per pixel, then RGBA -> RGB (a 3-byte fancy index is
        # ~8x slower); masked copies with cv2.copyTo (~100x faster than numpy's here).
        colour = self._palette_rgba(g.palette).take(label)
        colour_rgb = cv2.cvtColor(colour.view(np.uint8).reshape(*label.shape, 4),
                                  cv2.COLOR_RGBA2RGB)  # fmt: skip
        zg = z.astype(np.float32)  # (rows, 1)
        r0 = self._ground_row0
        nearer = zg < depth_m[r0:]
        nearer &= zg < c.far_m
        _masked_copy(colour_rgb, nearer, rgb[r0:])
        np.copyto(depth_m[r0:], zg, where=nearer)
        # What neither TinyRenderer nor the ground covered is sky.
        _masked_copy(self._sky, depth_m >= c.far_m, rgb)

    def _palette_rgba(self, palette: np.ndarray) -> np.ndarray:
        """``palette`` (K, 3) uint8 as K uint32 words holding R, G, B, 0 in memory order."""
        if self._palette_src is not palette:
            words = np.zeros((len(palette), 4), dtype=np.uint8)
            words[:, :3] = palette
            self._palette_words = words.view(np.uint32).ravel()
            self._palette_src = palette
        return self._palette_words


def _masked_copy(src: np.ndarray, mask: np.ndarray, dst: np.ndarray) -> None:
    """``dst[mask] = src[mask]`` in place; dst must be C-contiguous (a row slice is)."""
    out = cv2.copyTo(src, mask.view(np.uint8), dst)
    if out.ctypes.data != dst.ctypes.data:  # OpenCV reallocated: never expected, but exact
        dst[...] = out


GROUND_LABELS = ("grass", "asphalt", "line", "sea")
_GROUND_MARGIN_M = 70.0


def build_ground_map(world: WorldSpec, road: Road, resolution_m: float = 0.1) -> GroundMap:
    """Rasterise verges (grass), road, lane lines and sea of ``world`` for
    :class:`ForwardCamera`'s analytic ground (labels: GROUND_LABELS)."""
    pts = road.points
    lo = pts.min(axis=0) - _GROUND_MARGIN_M
    hi = pts.max(axis=0) + _GROUND_MARGIN_M
    cols, rows = (np.ceil((hi - lo) / resolution_m) + 1).astype(int)
    labels = np.zeros((rows, cols), dtype=np.uint8)
    # Vertex normals from the mean of neighbouring segment headings.
    seg = np.diff(pts, axis=0)
    h_seg = np.arctan2(seg[:, 1], seg[:, 0])
    h_prev = np.concatenate([[h_seg[0]], h_seg])
    h_next = np.concatenate([h_seg, [h_seg[-1]]])
    heading = h_prev + np.remainder(h_next - h_prev + np.pi, 2 * np.pi) / 2.0 - np.pi / 2.0
    right = np.stack([np.sin(heading), -np.cos(heading)], axis=1)
    shift = 3  # cv2 sub-pixel bits

    def px(xy: np.ndarray) -> np.ndarray:
        return np.rint((xy - lo) / resolution_m * (1 << shift)).astype(np.int32)

    def stroke(lateral_m: float, width_m: float, label: int) -> None:
        line = px(pts + lateral_m * right)
        thick = max(1, round(width_m / resolution_m))
        cv2.polylines(labels, [line], False, label, thick, cv2.LINE_8, shift)

    hw = road.half_width_m
    sea = 1.0 if world.sea_side == "right" else -1.0
    sea_w = _GROUND_MARGIN_M - 5.0
    stroke(sea * (hw + CLIFF_OFFSET_M + sea_w / 2.0), sea_w, GROUND_LABELS.index("sea"))
    stroke(0.0, 2.0 * hw, GROUND_LABELS.index("asphalt"))
    line_label = GROUND_LABELS.index("line")
    for side in (-1.0, 1.0):
        stroke(side * (hw - LINE_INSET_M - LINE_W_M / 2.0), LINE_W_M, line_label)
    s_pts = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    dashes = [
        px(np.array([road.point_at(a)[:2], road.point_at(a + DASH_M)[:2]]))
        for a in np.arange(0.0, s_pts[-1] - DASH_M, 2.0 * DASH_M)
    ]
    cv2.polylines(labels, dashes, False, line_label, 1, cv2.LINE_8, shift)
    palette = np.array([PALETTE[name] for name in GROUND_LABELS], dtype=np.uint8)
    return GroundMap(labels, (float(lo[0]), float(lo[1])), resolution_m, palette)
