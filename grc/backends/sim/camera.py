"""The sim's top-down camera: foam outlines and the robot rendered over a fixed background.

Ideal: pixel ``(u, v) = px_per_m * (x, y) + margin_px``, pixel centres at integer
coordinates; the image is the map plus ``margin_px`` on every side (``camera.margin``,
in whole pixels: 0 images exactly the map). It sees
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

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.geometry import inset_polygon, transform_points
from grc.core.recent import Recent


@dataclass(frozen=True, eq=False)
class ParticleOutline:
    """A block outline that follows particles: ``rest`` ``(q, 2)`` mm, each point moved
    by the ``w``-weighted mean displacement of particles ``idx`` (both ``(q, k)``);
    ``particles`` is the block's slice of the global particle arrays."""

    rest: np.ndarray
    idx: np.ndarray
    w: np.ndarray
    particles: slice

    def key(self, pos: np.ndarray) -> np.ndarray:
        """The positions the outline depends on (equal keys: equal outlines)."""
        return pos[self.particles]

    def deformed(self, pos: np.ndarray, rest: np.ndarray) -> np.ndarray | None:
        """The outline for particle positions ``pos`` (rest ``rest``), mm; ``None`` when
        the block is exactly at rest (the cached rest polygon is drawn)."""
        if np.array_equal(pos[self.particles], rest[self.particles]):
            return None
        return self.rest + np.einsum("qk,qkd->qd", self.w, pos[self.idx] - rest[self.idx])


@dataclass(frozen=True, eq=False)
class LoopOutline:
    """A block outline that is an ordered, counter-clockwise loop of vertex indices."""

    loop: np.ndarray

    def key(self, pos: np.ndarray) -> np.ndarray:
        """The positions the outline depends on (equal keys: equal outlines)."""
        return pos[self.loop]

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

    A frame is the *scene* (background, rigid obstacles, foam) with the robot filled on
    top, then noise. The scene is cached between frames and only the bands of rows where
    a block's drawn polygon changed are redrawn (a moving block's old and new rows; a
    block asleep or at rest is not touched), in the same order as a full redraw, so the
    pixels are those of one (``render(..., full=True)``, which tests compare). Fresh
    noise is added to every pixel of every frame.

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
    margin_px : int
        Where the map's origin is in the image, whole pixels along u and v (the view
        past the map's edges; ``image_size`` includes it on both sides).
    """

    def __init__(self, spec, image_size: tuple[int, int], rigid, rest, body: np.ndarray, margin_px: int = 0):
        self.spec = spec
        w, h = image_size
        self.shape = (h, w, 3)
        self._scale = spec.px_per_mm * 16.0  # cv2 fixed point, shift = 4
        # Added after rounding: a whole-pixel shift (x 16 in fixed point) rasterizes alike.
        self._offset = np.int32(16 * int(margin_px))
        self._map_pixels = 3 * (h - 2 * int(margin_px)) * (w - 2 * int(margin_px))  # the map's, at margin 0
        self._half = 0.5 / spec.px_per_mm  # cv2.fillPoly also fills the pixels an edge crosses
        colour = lambda c: tuple(int(v) for v in c)  # noqa: E731
        self._foam_bgr, self._robot_bgr = colour(spec.foam_bgr), colour(spec.robot_bgr)
        # What does not deform, inset once (insetting commutes with moving the robot).
        rigid_px = [self._px(inset_polygon(p, self._half)) for p in rigid]
        self._rest = [self._px(inset_polygon(p, self._half)) for p in rest]
        self._body = inset_polygon(body, self._half)
        self._base = np.empty(self.shape, dtype=np.uint8)  # background and rigid obstacles
        self._base[:] = spec.background_bgr
        if rigid_px:
            half_bright = colour([c // 2 for c in spec.background_bgr])
            cv2.fillPoly(self._base, rigid_px, half_bright, lineType=cv2.LINE_8, shift=4)
        self._at_rest = self._base.copy()  # ... and every block at rest
        self._draw(self._at_rest, self._rest, 0)
        self._noise: tuple[np.ndarray, np.ndarray] | None = None
        self._forget()

    def _forget(self) -> None:
        """Start from the scene at rest (a new episode)."""
        self._scene = self._at_rest.copy()
        self._drawn = list(self._rest)  # the polygon drawn in the scene per block, fixed point
        self._seen: list[np.ndarray | None] = [None] * len(self._rest)  # the outline it came from

    def _px(self, poly: np.ndarray) -> np.ndarray:
        """Plane mm to image fixed point (1/16 px)."""
        px = np.rint(poly * self._scale).astype(np.int32)
        if self._offset:
            px += self._offset
        return px

    def _draw(self, image: np.ndarray, blocks: list[np.ndarray], row: int, robot=None) -> None:
        """Fill ``blocks`` then ``robot`` (fixed-point px) into ``image`` whose first row is
        frame row ``row``. Moving by whole pixels (multiples of 16 in fixed point) leaves
        cv2's integer rasterization unchanged."""
        shift = np.array([0, row * 16], dtype=np.int32)
        for poly in blocks:  # one call per block: overlapping blocks must not cancel out
            cv2.fillPoly(image, [poly - shift if row else poly], self._foam_bgr, lineType=cv2.LINE_8, shift=4)
        if robot is not None:
            cv2.fillPoly(image, [robot - shift if row else robot], self._robot_bgr, lineType=cv2.LINE_8, shift=4)

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: the scene at rest, and the noise bank drawn from ``rng``
        (nothing when noiseless)."""
        self._forget()
        if self.spec.noise_std > 0:
            self._noise = noise_bank(rng, float(self.spec.noise_std), int(np.prod(self.shape)), self._map_pixels)
        else:
            self._noise = None

    def render(self, outlines: list[np.ndarray | None], robot_pose: np.ndarray, rng: np.random.Generator,
               full: bool = False) -> np.ndarray:
        """A frame: ``outlines`` per foam block (mm, ``None`` at rest; pass the same array
        object again for an outline that did not change), the robot at ``robot_pose``
        ``[x mm, y mm, theta rad]``, noise drawn from ``rng``. ``full`` redraws the whole
        frame (the reference the cached scene must match) and leaves the cache alone."""
        polys = []
        for b, o in enumerate(outlines):
            if o is None:
                polys.append(self._rest[b])
            elif o is self._seen[b]:
                polys.append(self._drawn[b])
            else:
                polys.append(self._px(inset_polygon(o, self._half)))
        robot = self._px(transform_points(robot_pose, self._body))
        if full:
            image = self._base.copy()
            self._draw(image, polys, 0, robot)
        else:
            self._update(polys)
            self._seen = list(outlines)
            image = self._scene.copy()
            cv2.fillPoly(image, [robot], self._robot_bgr, lineType=cv2.LINE_8, shift=4)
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

    def _update(self, polys: list[np.ndarray]) -> None:
        """Redraw the scene's rows where a block's polygon changed."""
        changed = [b for b, (new, old) in enumerate(zip(polys, self._drawn))
                   if new is not old and not np.array_equal(new, old)]
        if changed:
            spans = [_rows(p) for p in polys]
            y0 = min(min(spans[b][0], _rows(self._drawn[b])[0]) for b in changed)
            y1 = max(max(spans[b][1], _rows(self._drawn[b])[1]) for b in changed)
            # Grow the band until it cuts no polygon drawn in it: cv2 clips an edge that
            # enters an image from above with other rounding than it steps it in a taller
            # image (one pixel in 122 frames of the paper path, measured).
            grown = True
            while grown:
                grown = False
                for a, z in spans:
                    if a < y1 and z > y0 and (a < y0 or z > y1):
                        y0, y1, grown = min(y0, a), max(y1, z), True
            y0, y1 = max(y0, 0), min(y1, self.shape[0])
            if y1 > y0:
                band = self._scene[y0:y1]
                band[:] = self._base[y0:y1]
                self._draw(band, [p for p, (a, z) in zip(polys, spans) if a < y1 and z > y0], y0)
        self._drawn = polys


class NoiseBanks:
    """Camera noise banks by the generator state they are drawn from: the newest ``size``.

    With common random numbers, run ``r`` of every controller resets its camera from the
    same generator state, and drawing the bank (1.5 M normals at 420 x 580) is ~25 ms. A
    hit returns the bank that state draws and leaves the generator in the state the draw
    leaves it in, so every later draw is unchanged. Banks are read-only.
    """

    def __init__(self, size: int = 16):
        self._banks: Recent[tuple[np.ndarray, np.ndarray, dict]] = Recent(size)

    def draw(self, rng: np.random.Generator, std: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``split_noise(np.rint(rng.normal(0.0, std, size=n)))``, advancing ``rng`` as it does."""
        key = (repr(rng.bit_generator.state), std, n)
        found = self._banks.get(key)
        if found is not None:
            rng.bit_generator.state = found[2]
            return found[0], found[1]
        # rng.normal(0.0, std, n) is 0.0 + std * the same standard normals: scaled and
        # rounded in place it is the same bank (a -0.0 for +0.0 splits alike), 25 % sooner.
        bank = rng.standard_normal(n)
        bank *= std
        up, down = split_noise(np.rint(bank, out=bank))
        up.flags.writeable = down.flags.writeable = False
        self._banks.put(key, (up, down, rng.bit_generator.state))
        return up, down


# This process's banks (each process of a pool has its own).
NOISE_BANKS = NoiseBanks()


def noise_bank(rng: np.random.Generator, std: float, n: int, n_map: int) -> tuple[np.ndarray, np.ndarray]:
    """A frame's noise bank for ``n`` image values of which ``n_map`` image the map:
    ``rng`` advances exactly as for a margin-0 camera (``2 * n_map`` normals), and every
    frame's window offset is drawn from the same range, so a camera margin leaves the
    run's other random draws (actuator noise) and so the physics as they are.

    Parameters
    ----------
    rng : numpy.random.Generator
        The run's generator.
    std : float
        Noise standard deviation, grey levels.
    n : int
        Values per frame (``h * w * 3``), the margin included.
    n_map : int
        Values per frame of the map alone (``n`` at margin 0).

    Returns
    -------
    (up, down) : tuple of ndarray of uint8
        ``n + n_map`` values each (``split_noise``): windows of ``n`` at ``n_map + 1`` offsets.
    """
    up, down = NOISE_BANKS.draw(rng, std, 2 * n_map)
    if n == n_map:
        return up, down
    # The margin's extra noise from a generator the run's state seeds without advancing it.
    state = hashlib.sha256(repr(rng.bit_generator.state).encode()).digest()
    extra_up, extra_down = NOISE_BANKS.draw(np.random.default_rng(int.from_bytes(state, "little")), std, n - n_map)
    up, down = np.concatenate([up, extra_up]), np.concatenate([down, extra_down])
    up.flags.writeable = down.flags.writeable = False
    return up, down


def split_noise(bank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whole-number noise ``bank`` (grey levels, float) as saturating uint8 parts ``(up,
    down)``: ``image + up - down`` clips like the sensor (two uint8 passes are 10x faster
    than one cv2.add of int16 noise).

    Equal to ``np.clip(bank, 0, 255).astype(np.uint8)`` and ``np.clip(-bank, 0, 255)...``;
    cv2's saturating conversion is 10x faster than the clips.

    >>> [p.tolist() for p in split_noise(np.array([-300.0, -2.0, 0.0, 3.0, 400.0]))]
    [[0, 0, 0, 3, 255], [255, 2, 0, 0, 0]]
    """
    column = np.ascontiguousarray(bank, dtype=np.float64).reshape(-1, 1)
    if len(column) <= 4:  # cv2 would read an array this small as one Scalar
        return np.clip(column, 0, 255).astype(np.uint8).reshape(-1), np.clip(-column, 0, 255).astype(np.uint8).reshape(-1)
    up = cv2.add(column, 0.0, dtype=cv2.CV_8U).reshape(-1)
    down = cv2.subtract(0.0, column, dtype=cv2.CV_8U).reshape(-1)
    return up, down


def _rows(poly: np.ndarray) -> tuple[int, int]:
    """Rows ``[y0, y1)`` that filling fixed-point ``poly`` can touch (a row's margin: cv2
    fills every pixel an edge crosses)."""
    ys = poly[:, 1]
    return int(ys.min()) // 16 - 1, -(-int(ys.max()) // 16) + 2
