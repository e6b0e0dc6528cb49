"""Foam segmentation calibrated on the reference frames (``grc.core.perception``,
"Segmentation"): colour modes by k-means, Fisher discriminants against the foam."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.errors import PerceptionError
from grc.core.frame import Frame
from grc.core.perception.settings import PerceptionSettings

# Discriminant channels are written as uint8 ``_MID + _SCALE * p``, ``p`` = signed
# position relative to the threshold in units of the mode separation: foam is <= _MID.
_MID = 128.0
_SCALE = 100.0


@dataclass(frozen=True, eq=False)
class SegmentationModel:
    """A foam/not-foam pixel classifier calibrated on reference frames.

    For each other colour mode ``k``, a Fisher discriminant between the foam mode and
    mode ``k`` with its threshold ``split`` of the way from the foam to mode ``k``; a
    pixel is foam when it is on the foam side of every one.

    Attributes
    ----------
    foam_bgr : ndarray, shape (3,)
        Mean foam colour, BGR grey levels.
    foam_cov : ndarray, shape (3, 3)
        Foam colour covariance, grey levels squared.
    modes_bgr : ndarray, shape (k, 3)
        The other colour modes' means (background, robot, ...), ``1 <= k <= 3``.
    separations : ndarray, shape (k,)
        Mahalanobis distance from the foam mode to each other mode (pooled standard
        deviations): how safely the classes part.
    transform : ndarray, shape (3, 4), float32
        Affine BGR -> discriminant map for ``cv2.transform``; foam where every output
        channel is ``<= 128``. Unused channels are constant 0.
    blur : int
        Gaussian kernel applied before classifying; 0 for none.
    """

    foam_bgr: np.ndarray
    foam_cov: np.ndarray
    modes_bgr: np.ndarray
    separations: np.ndarray
    transform: np.ndarray
    blur: int = 0


def segment(image: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """Foam mask of one frame.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
        BGR frame.
    model : SegmentationModel

    Returns
    -------
    ndarray, shape (h, w), bool
        True on foam.
    """
    if model.blur:
        image = cv2.GaussianBlur(image, (model.blur, model.blur), 0)
    channels = cv2.transform(image, model.transform)
    mask = cv2.inRange(channels, (0, 0, 0), (_MID, _MID, _MID))
    np.bitwise_and(mask, 1, out=mask)
    return mask.view(bool)


def _images(frames) -> list[np.ndarray]:
    images = [f.image if isinstance(f, Frame) else np.asarray(f) for f in frames]
    if not images:
        raise PerceptionError("calibration needs at least one reference frame")
    shape = images[0].shape
    for img in images:
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise PerceptionError(f"frames must be (h, w, 3) uint8 BGR, got {img.shape} {img.dtype}")
        if img.shape != shape:
            raise PerceptionError(f"reference frames differ in shape: {img.shape} vs {shape}")
    return images


def _flat_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is flat: not on an edge between two colours.

    Edge pixels mix two colours; left in, they can form colour modes of their own."""
    b, g, r = cv2.split(cv2.morphologyEx(image, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)))
    spread = cv2.max(cv2.max(b, g), r)  # the largest channel's spread, as .max(axis=2) (16x faster)
    return spread <= 3 * _median_u8(spread) + 1


def _median_u8(values: np.ndarray) -> float:
    """``float(np.median(values))`` of a uint8 array, from its histogram (no sort).

    >>> v = np.array([[3, 1, 200], [7, 7, 0]], np.uint8)
    >>> _median_u8(v) == float(np.median(v)), _median_u8(v[:1]) == float(np.median(v[:1]))
    (True, True)
    """
    cum = np.cumsum(np.bincount(values.ravel(), minlength=256))
    n = values.size
    lo = int(np.searchsorted(cum, (n - 1) // 2, side="right"))  # sorted[(n - 1) // 2]
    hi = int(np.searchsorted(cum, n // 2, side="right"))  # sorted[n // 2]
    return (lo + hi) / 2


def _sample_pixels(images, region: np.ndarray | None, blur: int, max_samples: int = 20_000):
    """Colour samples ``(n, 3)`` from flat pixels of all frames, and whether each is in ``region``.

    20,000 samples estimate four colour modes well and keep k-means at ~70 ms: it runs
    once per execution, before the first state.
    """
    colours, inside = [], []
    per_frame = max(1, max_samples // len(images))
    for img in images:
        if blur:
            img = cv2.GaussianBlur(img, (blur, blur), 0)
        keep = np.flatnonzero(_flat_pixels(img))
        keep = keep[:: max(1, len(keep) // per_frame)]
        colours.append(img.reshape(-1, 3)[keep].astype(np.float64))
        if region is not None:
            inside.append(region.reshape(-1)[keep])
    return np.concatenate(colours), (np.concatenate(inside) if region is not None else None)


def _kmeans(x: np.ndarray, seed: np.ndarray, k: int, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic k-means: the first centre at ``seed``, the rest by farthest point."""
    centres = [np.asarray(seed, dtype=float)]
    nearest = ((x - centres[0]) ** 2).sum(axis=1)
    for _ in range(1, k):
        centres.append(x[int(np.argmax(nearest))])
        nearest = np.minimum(nearest, ((x - centres[-1]) ** 2).sum(axis=1))
    c = np.array(centres)
    xt = np.ascontiguousarray(x.T)
    labels = np.zeros(len(x), dtype=np.intp)
    for _ in range(iterations):
        labels = _nearest(_sq_dist(xt, c))
        counts = np.bincount(labels, minlength=k)
        sums = np.stack([np.bincount(labels, weights=xt[j], minlength=k) for j in range(3)], axis=1)
        new = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], c)
        if np.allclose(new, c, atol=1e-3):
            break
        c = new
    return c, labels


def _nearest(d: np.ndarray) -> np.ndarray:
    """``d.argmin(axis=0)`` of finite distances ``d`` (k, n): the first nearest centre,
    by a strict comparison per centre (3x faster than numpy's reduction across rows)."""
    best = d[0].copy()
    labels = np.zeros(d.shape[1], dtype=np.intp)
    for i in range(1, len(d)):
        closer = d[i] < best
        labels = np.where(closer, i, labels)
        np.minimum(best, d[i], out=best)  # equal distances: the same value either way
    return labels


def _sq_dist(xt: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distances ``(k, n)`` from points ``xt`` (3, n) to centres ``c`` (k, 3).

    Channel by channel on contiguous rows: the same sums in the same order as
    ``((x[:, None] - c[None]) ** 2).sum(axis=2)`` (bit-identical labels), ~10x faster.
    """
    out = np.empty((len(c), xt.shape[1]))
    for i, ci in enumerate(c):
        d = xt[0] - ci[0]
        np.multiply(d, d, out=out[i])
        for ch in (1, 2):
            d = xt[ch] - ci[ch]
            out[i] += d * d
    return out


def _robust_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (regularised by 1 grey level^2) after trimming beyond 3.5 sigma."""
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False) + np.eye(3) if len(x) > 3 else np.eye(3)
    d2 = np.einsum("ni,ij,nj->n", x - mean, np.linalg.inv(cov), x - mean)
    kept = x[d2 <= 3.5**2]
    if len(kept) > 3:
        mean = kept.mean(axis=0)
        cov = np.cov(kept, rowvar=False) + np.eye(3)
    return mean, cov


def fit_segmentation(
    frames,
    settings: PerceptionSettings,
    *,
    foam_bgr=None,
    foam_region: np.ndarray | None = None,
) -> SegmentationModel:
    """Calibrate the foam classifier on reference frames of the undeformed scene.

    The colours of flat (non-edge) pixels are clustered into ``settings.colour_modes``
    modes; the foam mode is identified by a hint, and its statistics then come from
    the data, so the classifier follows the camera's actual colours. A colour absent
    from the reference frames is judged by the same discriminants and may read as
    foam: the reference frames must show all the camera will see, the robot included.

    Parameters
    ----------
    frames : sequence of Frame or ndarray
        Reference frames (BGR uint8), all one shape.
    settings : PerceptionSettings
    foam_bgr : array_like, shape (3,), optional
        Approximate foam colour: the mode nearest it is foam.
    foam_region : ndarray, shape (h, w), bool, optional
        Where foam is expected (e.g. ``polygon_mask`` of the model's blocks): the mode
        covering most of it is foam. Takes precedence over ``foam_bgr``.

    Returns
    -------
    SegmentationModel

    Raises
    ------
    PerceptionError
        No hint, or no colour mode other than foam.
    """
    images = _images(frames)
    if foam_bgr is None and foam_region is None:
        raise PerceptionError("segmentation: give foam_bgr (approximate foam colour) or foam_region (expected foam mask)")
    region = None
    if foam_region is not None:
        region = np.asarray(foam_region, dtype=bool)
        if region.shape != images[0].shape[:2]:
            raise PerceptionError(f"foam_region is {region.shape}, frames are {images[0].shape[:2]}")
    x, inside = _sample_pixels(images, region, settings.blur)
    if inside is not None and not inside.any():
        raise PerceptionError("segmentation: foam_region covers no usable pixel")
    seed = np.median(x[inside], axis=0) if inside is not None else np.asarray(foam_bgr, dtype=float)
    centres, labels = _kmeans(x, seed, settings.colour_modes)
    if inside is not None:
        foam = int(np.argmax(np.bincount(labels[inside], minlength=len(centres))))
    else:
        foam = int(np.argmin(((centres - seed) ** 2).sum(axis=1)))

    stats = {k: _robust_stats(x[labels == k]) for k in range(len(centres)) if np.count_nonzero(labels == k) > 0}
    foam_members = labels == foam
    while True:  # merge modes too close to the foam (k-means split the foam) into it
        mu_f, cov_f = _robust_stats(x[foam_members])
        others: dict[int, float] = {}
        merged = False
        for k, (mu_k, cov_k) in stats.items():
            if k == foam or np.any(foam_members & (labels == k)):
                continue
            delta = mu_k - mu_f
            sep = float(np.sqrt(delta @ np.linalg.solve((cov_f + cov_k) / 2, delta)))
            if sep < settings.min_separation:
                foam_members = foam_members | (labels == k)
                merged = True
            else:
                others[k] = sep
        if not merged:
            break
    if not others:
        raise PerceptionError(
            f"segmentation: no colour mode differs from the foam by {settings.min_separation} standard deviations; "
            "the reference frames show foam only, or the foam colour is not separable"
        )

    rows = np.zeros((3, 4))
    modes, seps = [], []
    for row, (k, sep) in enumerate(sorted(others.items(), key=lambda kv: kv[1])):
        mu_k, cov_k = stats[k]
        w = np.linalg.solve((cov_f + cov_k) / 2, mu_k - mu_f)
        a, b = w @ mu_f, w @ mu_k
        t = a + settings.split * (b - a)
        rows[row, :3] = _SCALE * w / (b - a)
        rows[row, 3] = _MID - _SCALE * t / (b - a)
        modes.append(mu_k)
        seps.append(sep)
    return SegmentationModel(
        foam_bgr=mu_f,
        foam_cov=cov_f,
        modes_bgr=np.array(modes),
        separations=np.array(seps),
        transform=rows.astype(np.float32),
        blur=settings.blur,
    )
