"""Material constraints of the XPBD foam (numba kernels), units mm, kg, s.

Per triangle, the fixed-corotated energy density ``mu |F - R|^2 + lam/2 (det F - 1)^2``
(``F`` the deformation gradient, ``R`` its rotation) split into two XPBD constraints:

- deviatoric ``C_D = |F - R|_F`` with compliance ``1 / (2 mu V)``;
- area ``C_H = det F - 1`` with compliance ``1 / (lam V)``;

``V`` the triangle's rest area times the block height (a plane-stress slab). ``dC_D/dF =
(F - R) / C_D``: the rotation's variation drops out because ``(F - R) : dR = 0`` for the
polar ``R``. ``dC_H/dF`` is the cofactor of ``F``. A hard inequality ``det F >= j_min``
(foam densifies: it does not squash to nothing) keeps deep pushes from inverting
triangles.

Each vertex also has a zero-length tether to its rest position (the glue to the acrylic
sheet, see the package docstring) with compliance ``tether_alpha``, its force capped at
what it holds at ``tether_reach`` (the glued base's shear plateau).

Kernels update ``x`` in place, Gauss-Seidel, and accumulate the XPBD multipliers in
``lam_*`` (reset to zero at the start of every substep by the caller).
"""

from __future__ import annotations

import math

import numpy as np

from grc.core.jit import cached_njit

# A triangle this far below the floor (in det F: 1e-4 of a 50 mm^2 triangle's area is
# 0.005 mm^2) is not yet untangled; closer is round-off of the last projection.
FLOOR_TOL = 1e-4


def rest_shapes(rest: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse rest edge matrices ``(t, 2, 2)`` and rest areas ``(t,)`` (mm^2).

    ``Dm = [x1 - x0, x2 - x0]`` (columns); ``F = Ds Dm^-1``.

    >>> dminv, area = rest_shapes(np.array([[0., 0.], [2., 0.], [0., 1.]]), np.array([[0, 1, 2]]))
    >>> dminv[0].tolist(), area.tolist()
    ([[0.5, 0.0], [0.0, 1.0]], [1.0])
    """
    a, b, c = rest[triangles[:, 0]], rest[triangles[:, 1]], rest[triangles[:, 2]]
    dm = np.stack([b - a, c - a], axis=-1)  # (t, 2, 2): columns are edges
    area = 0.5 * np.linalg.det(dm)
    return np.linalg.inv(dm), area


def lame(e_pa: float, nu: float) -> tuple[float, float]:
    """Plane-stress Lame parameters ``(mu, lam)`` in mm-kg-s units from ``E`` in Pa.

    ``mu = E / (2 (1 + nu))``, ``lam = E nu / (1 - nu^2)``; ``1 Pa = 1e-3 kg / (mm s^2)``.

    >>> [round(v, 6) for v in lame(30e3, 0.3)]
    [11.538462, 9.89011]
    """
    e = 1e-3 * e_pa
    return e / (2.0 * (1.0 + nu)), e * nu / (1.0 - nu * nu)


@cached_njit()
def _apply(x, w, i0, i1, i2, g1x, g1y, g2x, g2y, c, alpha, lam_old):
    """One XPBD step on a triangle constraint with gradients ``g1, g2`` (``g0 = -g1 - g2``).
    Returns the multiplier increment."""
    g0x, g0y = -g1x - g2x, -g1y - g2y
    denom = (w[i0] * (g0x * g0x + g0y * g0y) + w[i1] * (g1x * g1x + g1y * g1y)
             + w[i2] * (g2x * g2x + g2y * g2y) + alpha)
    if denom <= 1e-300:
        return 0.0
    dl = (-c - alpha * lam_old) / denom
    x[i0, 0] += w[i0] * g0x * dl
    x[i0, 1] += w[i0] * g0y * dl
    x[i1, 0] += w[i1] * g1x * dl
    x[i1, 1] += w[i1] * g1y * dl
    x[i2, 0] += w[i2] * g2x * dl
    x[i2, 1] += w[i2] * g2y * dl
    return dl


@cached_njit()
def _rotation(f00, f01, f10, f11):
    """``(cos, sin)`` of the rotation of the 2-D polar decomposition ``F = R S``: the
    angle ``atan2(f10 - f01, f00 + f11)``, without trigonometry."""
    c, s = f00 + f11, f10 - f01
    n = math.sqrt(c * c + s * s)
    if n < 1e-300:
        return 1.0, 0.0
    return c / n, s / n


@cached_njit()
def _deformation(x, tri, dminv, t):
    i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
    e1x, e1y = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1]
    e2x, e2y = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1]
    a, b, c, d = dminv[t, 0, 0], dminv[t, 0, 1], dminv[t, 1, 0], dminv[t, 1, 1]
    return (e1x * a + e2x * c, e1x * b + e2x * d, e1y * a + e2y * c, e1y * b + e2y * d)


@cached_njit()
def project_triangles(x, w, tri, dminv, alpha_d, alpha_h, lam_d, lam_h, active, inv_h2):
    """One Gauss-Seidel pass over the ``active`` triangles: deviatoric, then area.

    ``alpha_d``, ``alpha_h`` ``(t,)``: compliances (mm/N-like units of 1/(kg/s^2) scaled by
    volume, see module docstring); ``inv_h2``: ``1 / h^2`` (1/s^2). A triangle's three
    vertices are read once and stored once (the two projections work in registers; the
    same arithmetic as ``_apply`` twice, bit for bit): 80 -> 70 ns per triangle.
    """
    for k in range(active.shape[0]):
        t = active[k]
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        a, b, c, d = dminv[t, 0, 0], dminv[t, 0, 1], dminv[t, 1, 0], dminv[t, 1, 1]
        w0, w1, w2 = w[i0], w[i1], w[i2]
        x0x, x0y, x1x, x1y, x2x, x2y = x[i0, 0], x[i0, 1], x[i1, 0], x[i1, 1], x[i2, 0], x[i2, 1]
        # Deviatoric: C = |F - R|.
        e1x, e1y, e2x, e2y = x1x - x0x, x1y - x0y, x2x - x0x, x2y - x0y
        f00, f01, f10, f11 = e1x * a + e2x * c, e1x * b + e2x * d, e1y * a + e2y * c, e1y * b + e2y * d
        cs, sn = _rotation(f00, f01, f10, f11)
        m00, m01, m10, m11 = f00 - cs, f01 + sn, f10 - sn, f11 - cs
        cd = math.sqrt(m00 * m00 + m01 * m01 + m10 * m10 + m11 * m11)
        if cd > 1e-12:
            m00, m01, m10, m11 = m00 / cd, m01 / cd, m10 / cd, m11 / cd
            # G = dC/dF Dm^-T: column 0 is the gradient for vertex 1, column 1 for vertex 2.
            g1x, g1y = m00 * a + m01 * b, m10 * a + m11 * b
            g2x, g2y = m00 * c + m01 * d, m10 * c + m11 * d
            g0x, g0y = -g1x - g2x, -g1y - g2y
            alpha = alpha_d[t] * inv_h2
            denom = w0 * (g0x * g0x + g0y * g0y) + w1 * (g1x * g1x + g1y * g1y) + w2 * (g2x * g2x + g2y * g2y) + alpha
            if denom > 1e-300:
                dl = (-cd - alpha * lam_d[t]) / denom
                lam_d[t] += dl
                x0x += w0 * g0x * dl
                x0y += w0 * g0y * dl
                x1x += w1 * g1x * dl
                x1y += w1 * g1y * dl
                x2x += w2 * g2x * dl
                x2y += w2 * g2y * dl
        # Area: C = det F - 1; gradient cofactor(F) = [[f11, -f10], [-f01, f00]].
        e1x, e1y, e2x, e2y = x1x - x0x, x1y - x0y, x2x - x0x, x2y - x0y
        f00, f01, f10, f11 = e1x * a + e2x * c, e1x * b + e2x * d, e1y * a + e2y * c, e1y * b + e2y * d
        j = f00 * f11 - f01 * f10
        g1x, g1y = f11 * a - f10 * b, -f01 * a + f00 * b
        g2x, g2y = f11 * c - f10 * d, -f01 * c + f00 * d
        g0x, g0y = -g1x - g2x, -g1y - g2y
        alpha = alpha_h[t] * inv_h2
        denom = w0 * (g0x * g0x + g0y * g0y) + w1 * (g1x * g1x + g1y * g1y) + w2 * (g2x * g2x + g2y * g2y) + alpha
        if denom > 1e-300:
            dl = (-(j - 1.0) - alpha * lam_h[t]) / denom
            lam_h[t] += dl
            x0x += w0 * g0x * dl
            x0y += w0 * g0y * dl
            x1x += w1 * g1x * dl
            x1y += w1 * g1y * dl
            x2x += w2 * g2x * dl
            x2y += w2 * g2y * dl
        x[i0, 0], x[i0, 1], x[i1, 0], x[i1, 1], x[i2, 0], x[i2, 1] = x0x, x0y, x1x, x1y, x2x, x2y


@cached_njit()
def project_floor(x, w, tri, dminv, active, j_min):
    """Densification floor ``det F >= j_min``: hard (zero compliance), pushing only.

    The caller passes ``w`` with the vertices the robot holds zeroed, so a triangle
    wrapped round a robot corner is opened by moving its free vertices, not by pushing
    the held ones back into the robot (which the contact pass would undo, leaving the
    triangle inverted). Returns how many triangles were found more than ``FLOOR_TOL``
    below the floor (the solver's untangling passes run until none is).
    """
    unresolved = 0
    for k in range(active.shape[0]):
        t = active[k]
        f00, f01, f10, f11 = _deformation(x, tri, dminv, t)
        j = f00 * f11 - f01 * f10
        if j < j_min:
            if j < j_min - FLOOR_TOL:
                unresolved += 1
            a, b, c, d = dminv[t, 0, 0], dminv[t, 0, 1], dminv[t, 1, 0], dminv[t, 1, 1]
            g1x, g1y = f11 * a - f10 * b, -f01 * a + f00 * b
            g2x, g2y = f11 * c - f10 * d, -f01 * c + f00 * d
            _apply(x, w, tri[t, 0], tri[t, 1], tri[t, 2], g1x, g1y, g2x, g2y, j - j_min, 0.0, 0.0)
    return unresolved


@cached_njit()
def project_tethers(x, w, rest, tether_alpha, tether_reach, lam_t, active, inv_h2):
    """One pass of zero-length tethers ``x_i - rest_i = 0`` (the glue), their force
    growing with the distance from rest up to ``tether_reach[i]`` mm and constant beyond
    (the glued base's shear plateau, package docstring; ``inf``: linear). The two
    multipliers of a vertex (force times ``h^2``, a vector) are accumulated together and
    their length clamped to ``reach / alpha``, what the tether holds at that distance.
    """
    for k in range(active.shape[0]):
        i = active[k]
        if w[i] == 0.0 or tether_alpha[i] < 0.0:
            continue
        alpha = tether_alpha[i] * inv_h2
        denom = w[i] + alpha
        lx = lam_t[i, 0] + (-(x[i, 0] - rest[i, 0]) - alpha * lam_t[i, 0]) / denom
        ly = lam_t[i, 1] + (-(x[i, 1] - rest[i, 1]) - alpha * lam_t[i, 1]) / denom
        cap = tether_reach[i] / alpha
        n = math.sqrt(lx * lx + ly * ly)
        if n > cap:
            lx, ly = lx * (cap / n), ly * (cap / n)
        x[i, 0] += w[i] * (lx - lam_t[i, 0])
        x[i, 1] += w[i] * (ly - lam_t[i, 1])
        lam_t[i, 0], lam_t[i, 1] = lx, ly


def tether_energy(k: np.ndarray, reach: np.ndarray, d: np.ndarray) -> float:
    """The glue's energy, kg mm^2 / s^2 (1e-6 J): per vertex ``k d^2 / 2`` up to ``reach``
    and ``k reach (d - reach / 2)`` beyond (constant force ``k reach``); ``k`` (kg / s^2),
    ``reach`` and the distances from rest ``d`` (mm) per vertex.

    >>> tether_energy(np.array([2.0, 2.0]), np.array([1.0, np.inf]), np.array([3.0, 3.0]))
    14.0
    """
    r = np.minimum(d, reach)
    return float(np.sum(k * r * (d - 0.5 * r)))


@cached_njit()
def triangle_energy(x, tri, dminv, vol, mu, lam, out):
    """Fixed-corotated energy per triangle into ``out (t,)``, kg mm^2 / s^2 (1e-6 J).

    ``vol``: rest volume (mm^3); ``mu``, ``lam`` per triangle (kg / (mm s^2)).
    """
    for t in range(tri.shape[0]):
        f00, f01, f10, f11 = _deformation(x, tri, dminv, t)
        cs, sn = _rotation(f00, f01, f10, f11)
        m00, m01, m10, m11 = f00 - cs, f01 + sn, f10 - sn, f11 - cs
        j = f00 * f11 - f01 * f10
        out[t] = vol[t] * (mu[t] * (m00 * m00 + m01 * m01 + m10 * m10 + m11 * m11) + 0.5 * lam[t] * (j - 1.0) ** 2)
