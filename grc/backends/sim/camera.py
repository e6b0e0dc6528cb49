"""The sim's top-down camera: foam outlines and the robot rendered over a fixed background.

Ideal: pixel ``(u, v) = px_per_m * (x, y)``, pixel centres at integer coordinates. It sees
the background, rigid obstacles (the background colour at half brightness), each foam
block filled inside its *deformed outline*, then the robot on top, occluding; then seeded
Gaussian noise (``camera.noise_std`` grey levels). Polygons are drawn inset by half a
pixel, because ``cv2.fillPoly`` also fills the pixels an edge crosses: foam pixels x mm^2
per pixel equal the foam area (within 0.6 %).

A block's deformed outline comes from its engine in one of two forms (``Outline``):
``ParticleOutline``, the block's true polygon resampled with each point displaced like
its nearest boundary particles (the lattice engines: the undeformed frame shows exactly
the real blocks), or ``LoopOutline``, an ordered boundary loop of mesh vertices (a mesh
engine such as XPBD: the outline is the loop's vertices where they are).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.geometry import inset_polygon, transform_points


@dataclass(frozen=True, eq=False)
class ParticleOutline:
    """A block outline that follows particles: ``rest`` ``(q, 2)`` mm, each point moved
    by the ``w``-weighted mean displacement of particles ``idx`` (both ``(q, k)``);
    ``particles`` is the block's slice of the global particle arrays."""

    rest: np.ndarray
    idx: np.ndarray
    w: np.ndarray
    particles: slice

    def deformed(self, pos: np.ndarray, rest: np.ndarray) -> np.ndarray | None:
        """The outline for particle positions ``pos`` (rest ``rest``), mm; ``None`` when
        the block is exactly at rest (the cached rest polygon is drawn)."""
        u = pos - rest
        if not u[self.particles].any():
            return None
        return self.rest + np.einsum("qk,qkd->qd", self.w, u[self.idx])


@dataclass(frozen=True, eq=False)
class LoopOutline:
    """A block outline that is an ordered, counter-clockwise loop of vertex indices."""

    loop: np.ndarray

    def deformed(self, pos: np.ndarray, rest: np.ndarray) -> np.ndarray | None:
        """The loop's vertices at ``pos``, mm; ``None`` when they are all at rest."""
        if np.array_equal(pos[self.loop], rest[self.loop]):
            return None
        return pos[self.loop]


Outline = ParticleOutline | LoopOutline


def rest_outline(outline: Outline, rest: np.ndarray) -> np.ndarray:
    """The undeformed outline of a block, mm (``rest``: the engine's rest positions)."""
    return outline.rest if isinstance(outline, ParticleOutline) else rest[outline.loop]


class Camera:
    """Renders frames of the sim (see the module docstring).

    Parameters
    ----------
    spec : grc.scenario.CameraSpec
        Colours (BGR), ``px_per_mm`` and ``noise_std`` (grey levels).
    image_size : (int, int)
        ``(width, height)``, pixels.
    rigid : sequence of ndarray
        Rigid obstacles, counter-clockwise, mm.
    rest : sequence of ndarray
        Each foam block's undeformed outline, counter-clockwise, mm.
    body : ndarray, shape (k, 2)
        The robot's drawn outline in its own frame, counter-clockwise, mm.
    """

    def __init__(self, spec, image_size: tuple[int, int], rigid, rest, body: np.ndarray):
        self.spec = spec
        w, h = image_size
        self.shape = (h, w, 3)
        self._scale = spec.px_per_mm * 16.0  # cv2 fixed point, shift = 4
        self._half = 0.5 / spec.px_per_mm  # cv2.fillPoly also fills the pixels an edge crosses
        self._background = np.empty(self.shape, dtype=np.uint8)
        self._background[:] = spec.background_bgr
        # What does not deform, inset once (insetting commutes with moving the robot).
        self._rigid = [self._px(inset_polygon(p, self._half)) for p in rigid]
        self._rest = [self._px(inset_polygon(p, self._half)) for p in rest]
        self._body = inset_polygon(body, self._half)
        self._noise: tuple[np.ndarray, np.ndarray] | None = None

    def _px(self, poly: np.ndarray) -> np.ndarray:
        return np.rint(poly * self._scale).astype(np.int32)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the noise bank for this episode from ``rng`` (nothing when noiseless)."""
        if self.spec.noise_std > 0:
            bank = np.rint(rng.normal(0.0, self.spec.noise_std, size=2 * int(np.prod(self.shape))))
            # Split into saturating uint8 parts: image + up - down clips like the sensor.
            self._noise = (np.clip(bank, 0, 255).astype(np.uint8), np.clip(-bank, 0, 255).astype(np.uint8))
        else:
            self._noise = None

    def render(self, outlines: list[np.ndarray | None], robot_pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A frame: ``outlines`` per foam block (mm, ``None`` at rest), the robot at
        ``robot_pose`` ``[x mm, y mm, theta rad]``, noise drawn from ``rng``."""
        cam = self.spec
        image = self._background.copy()
        colour = lambda c: tuple(int(v) for v in c)  # noqa: E731
        if self._rigid:
            cv2.fillPoly(image, self._rigid, colour([c // 2 for c in cam.background_bgr]), lineType=cv2.LINE_8, shift=4)
        foam = [r if o is None else self._px(inset_polygon(o, self._half)) for o, r in zip(outlines, self._rest)]
        for poly in foam:  # one call per block: overlapping blocks must not cancel out
            cv2.fillPoly(image, [poly], colour(cam.foam_bgr), lineType=cv2.LINE_8, shift=4)
        robot = self._px(transform_points(robot_pose, self._body))
        cv2.fillPoly(image, [robot], colour(cam.robot_bgr), lineType=cv2.LINE_8, shift=4)
        if self._noise is None:
            return image
        # A window at a random offset into the reset's noise bank: fresh noise per frame
        # without drawing h * w * 3 normals each time (5 ms at 420 x 580).
        up, down = self._noise
        n = image.size
        start = int(rng.integers(0, len(up) - n + 1))
        flat = image.reshape(-1, 1)
        cv2.add(flat, up[start : start + n].reshape(-1, 1), dst=flat)
        cv2.subtract(flat, down[start : start + n].reshape(-1, 1), dst=flat)
        return image
