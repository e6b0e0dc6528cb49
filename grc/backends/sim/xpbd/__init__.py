"""A foam model that can be crushed: 2-D XPBD triangle meshes pushed by a kinematic robot.

Why
---
The pymunk particle lattice of ``grc.backends.sim`` tunnels and folds beyond about 20 mm
of intrusion. Here each block is a triangle mesh of about 10 mm solved by XPBD (Macklin,
Mueller and Chentanez 2016): constraints projected Gauss-Seidel with compliance, so
stiff foam needs no tiny time step, contact is a position projection (nothing
tunnels), and a floor on each triangle's area keeps deep pushes from inverting it.
Measured basis: ``deep-foam.md`` (research notes of the project).
The sim backend runs it with ``backend.sim.model: xpbd`` (``grc.backends.sim.xpbd_foam``:
materials from the scenario, boundary-loop outlines for the camera, the abort guards).

Units
-----
Inside: mm, kg, s (forces kg mm / s^2 = 1e-3 N, stresses kg / (mm s^2) = 1e3 Pa, so a
Young's modulus in Pa converts as ``E_mm = 1e-3 E_Pa``). Poses ``[x mm, y mm, theta rad]``.
``reaction_force()`` reports N, ``energy()`` J.

The model
---------
- Material (``constraints``): fixed-corotated, plane stress, per triangle a deviatoric
  constraint ``|F - R|`` with compliance ``1 / (2 mu V)`` and an area constraint
  ``det F - 1`` with compliance ``1 / (lam V)``; ``mu = E / (2 (1 + nu))``, ``lam = E nu /
  (1 - nu^2)`` (plane stress: the block's top is free, so its in-plane modulus under
  uniaxial stress is exactly ``E``), ``V`` = rest area x block height (50 mm). A hard
  floor ``det F >= 0.25`` models densification and prevents inversion; it moves only
  vertices the robot does not hold, so a triangle wrapped round a robot corner opens
  instead of fighting the contact.
- Mass scaling (``XpbdSettings.kh``): the foam is moved quasi-statically, so its
  inertia is a numerical device. The density is chosen so an elastic wave crosses
  ``kh = 0.35`` of an element per substep: ``rho = (E / (1 - nu^2)) h^2 / (kh^2 dx^2)``.
  With the real 30 kg/m^3 the solver is far from converged in 3 iterations: forces
  come out 2.5x high and triangles invert (deep-foam.md).
- Contact (``contact``), inside every iteration so nothing tunnels: vertices inside the
  robot polygon go to its nearest edge, with Coulomb friction against the robot's own
  motion (translation and rotation); the robot's convex corners push the nearest
  boundary edge of a block they enter (within 6 mm, under half an element), so a corner
  cannot slip between surface vertices; boundary vertices of one block inside another
  are pushed out through the nearest edge (squeezed neighbours touch); a boundary
  vertex inside one of its own block's skin triangles (the triangle on a boundary
  edge) is pushed back out through that edge (self-contact: the surface does not fold
  through itself), every iteration; once per substep (the last elastic iteration,
  before the untangling passes) one inside any other triangle of its block (carried
  past a skin triangle into the interior within one iteration) is pushed out through
  the nearest boundary edge not its own (``contact.self_contact_deep``).
- The glue (``FoamMaterial.glue``, ``glue_strain``): the real blocks are glued to an
  acrylic sheet, so they compress but do not shift, and spring back. Each vertex has a
  zero-length tether to its rest position, a foundation of stiffness ``glue * 3 mu / H``
  per mm^2 of footprint. Its scale (``solver.base_shear_stiffness``): a layer of height
  ``H`` glued at its base and sheared with a free top has a parabolic displacement
  profile whose mean is held by ``3 mu / H`` per unit area (the thin-layer limit). That
  parabola is the least shear energy any profile with a still base and a free top has
  for a given mean, so ``3 mu / H`` is the *softest* foundation a base-glued block can
  have, and ``glue = 1`` (bonded) is the default. Its force is capped: past a mean
  displacement of ``glue_strain H / 3`` (10 mm at the default base shear strain 0.6) it
  holds no harder (``solver.glue_reach``; the tether's multiplier is clamped, tested
  against the closed-form energy and the pull beyond the reach). Why: the linear bonded
  glue, pulling each vertex straight back to a rest position the robot now covers, with
  a force that grows without bound (at 45 mm, 31 kPa of base shear, more than ``E``),
  folds and flings the foam where the robot crushes it deep: of 40 random walks through
  the 10 mm gap (``tests/test_xpbd.py::random_gap_walk``) 26 fail with it (24 with
  self-contact past the skin), against 0 of 240 capped. The cap is the foam's own limit: open-cell foam's shear stress stops
  growing with strain once its cell walls buckle, and a base shear strain ``3 u / H`` of
  0.6 is well into that; its value is a modelling choice, measured (of 40 walks): 0
  fail at 0.3, 0.6 and 1.2 (0 of 200 at 0.6 and 1.2), 6 of 80 at 1.8. What else was
  tried against the folds, glue linear and bonded (fail of 40 walks): a densification
  constraint before the floor (a compliant ``det F >= j`` at 0.5 or 0.7, 5 or 30 times
  ``E``) 17-36 (29 without); ``j_min`` 0.4 11, 0.1 40; 8 iterations 20; half the
  travel per substep 20; robot-foam friction 0 24; more velocity damping (0.3, 0.6) 18,
  38; heavier mass scaling (``kh`` 0.2) 3, with ``j_min`` 0.4 2 of 240, but the
  reaction after a move is then out of equilibrium (75 N at 10 mm where the settled
  value is 27). The capped glue leaves the foam sound in the 10 mm gap drag (no
  triangle inverted, no vertex inside its own block, 0 mm left once settled), and the
  closed-form tests (rigid shift and turn under the reach, the 47 mm decay length of a
  2 mm push) are the bonded block's. What it costs: a deep push still shifts a block
  (block L of the quick scenario goes 15.9 mm past the map's edge on the quick gap
  path, 18 with the glue before, 9.4 uncapped), see Limits.
- Table friction (``FoamMaterial.table_friction``): Coulomb friction with the table at
  position level, static and kinetic, once per substep (in the last iteration, before
  the contacts): a vertex's slip over the substep is cut by ``mu N h^2 / m``, the
  displacement the friction force on its normal load ``N`` (the foam's *real* weight:
  ``density`` 30 kg/m^3 times ``height``) gives its mass-scaled mass ``m``. So it
  competes with the elastic forces as the real friction does: physically tiny (0.05 N
  for a whole 80 x 80 mm block at ``mu = 0.5``, against 15-90 N of contact), it moves
  nothing visible on glued or unglued foam (0.04 mm less carried in a 60 mm flat push);
  only a coefficient hundreds of times larger shows it (test: mu 0 / 100 / 1000 carry
  27.8 / 21.5 / 0.25 mm). What does hold pushed foam is the glue, and, while the robot
  moves, the mass-scaled inertia with the velocity damping: they act as a drag against
  the table frame (a free, unglued block pushed at 50 mm/s is held with 60 N at damping
  0.1; flung ahead of the robot at damping 0). Plowing, foam carried ahead of a flat
  front rather than jumping round it, comes from contact inside every iteration with
  robot-foam friction and the glue.
- Motion: per substep of ``h = 20 ms`` the robot moves at most 1 mm (any point, so
  turning counts), 3 iterations plus 2 untangling passes (floor and contact only),
  up to 8 while a pass still found a triangle below the floor or a contact deeper than
  ``SKIN`` (with 2, 1 of 240 random walks folds a triangle in passing);
  after each move 5 substeps with the robot still; velocity damping 0.1 per substep.
- Only blocks near the robot's swept disc, not yet back at rest, or touching those
  are simulated; a block away from the robot within 0.05 mm of rest is put exactly at
  rest and sleeps.

Limits
------
- Self-contact: in the 10 mm gap drag no boundary vertex ends inside its own block
  (with the glue before, a third of the bonded one and linear: up to 2.7 mm, 5 of 44
  moves). In 20 random walks through that gap (10 mm off centre, turned up to 0.3 rad,
  seeds 0-19) 84 of 1,573 moves end with an outline crossing itself, by 0.19 mm at
  most (skin triangles only: 109, up to 6.2 mm; without self-contact 210, 6.9 mm);
  every walk recovers, also without self-contact (0 of 120). The check past the skin
  runs once per substep: every iteration it leaves 35 crossings of 0.1 mm at most for
  +58 % of the paper path's physics, once +11 % (0.236 against 0.214 s, alternating
  in one process; self-contact in all costs 35 %, 0.175 s without).
- The glue's cap lets a block shift as a whole where the robot pushes it deep: pushed
  23 mm at its side, block L of the quick scenario moves up to 15.9 mm past the map's
  edge on the quick gap path (``tests/test_deep.py``). The sim camera's default margin
  (``camera.margin``, 20 mm) keeps it in view: camera vs ``compressed_mm2`` 0.9987 on
  that path, 0.998 on the quick scenario's planned path. At ``camera.margin: 0`` the
  camera does not see it: 0.940 and 0.961, 0.9993 and 0.9990 against the foam in view
  (the glue before: 18 mm, 0.86, 0.78; bonded and uncapped, which folds: 9.4 mm, 0.977,
  0.962).
- Nothing limits how far foam caught ahead of a flat front is carried: up to 148 mm in
  the gap drag, 99 mm on the paper path open loop (real foam would tear or tuck under).
- The robot moves at most ``max_travel`` (1 mm) per 20 ms substep, 50 mm/s: a faster
  ``max_speed`` (the default 0.1 m/s) takes the substeps it needs for contact, and the
  simulated time follows from them; a slower one is honoured (``move``'s ``duration``).
- Held still 30 mm deep, a vertex at the robot's corner, past the glue's reach (so
  the glue no longer stiffens it), chatters 0.035 mm between the corner and the edge
  contact: the energy wobbles by 2.3e-5 of itself (period 120 substeps), no drift.
- The reaction after a move (5 settle substeps) is below equilibrium, the more so the
  deeper: a full-width push into the pinned block gives 23.5 N at 10 mm and 79 N at 50
  mm, against 27.3 and 102 N after 200 more substeps.

Speed
-----
``python bench/bench_xpbd.py --repeat 9 --backend``: 0.223 s of physics per paper
path (median of 9 warm executions, the engine alone, one core); through the SimBackend
0.256 s against pymunk's 0.393 s (0.653, execution by execution, one run).

numba
-----
Hot loops are ``@cached_njit()`` (``grc.core.jit``: numba's ``njit(cache=True)``, or
uncached where numba has nowhere to write a cache). The cache is per module: a change to a kernel
in ``contact.py`` or ``constraints.py`` is not seen by a cached caller in
``solver.py`` (numba does not track cross-module dependencies); delete
``__pycache__`` after editing kernels. Where the package folder is read-only, numba
caches under ``NUMBA_CACHE_DIR`` or the user's home, and compiles per process when
neither is writable.
"""

from grc.backends.sim.xpbd.mesh import BlockMesh, Mesh, build_mesh, mesh_block
from grc.backends.sim.xpbd.solver import FoamMaterial, XpbdFoam, XpbdSettings

__all__ = ["BlockMesh", "FoamMaterial", "Mesh", "XpbdFoam", "XpbdSettings", "build_mesh", "mesh_block"]
