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
  floor ``det F >= j_min`` (0.4) models densification and prevents inversion; it moves only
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
  through itself).
- The glue (``FoamMaterial.glue``): the real blocks are glued to an acrylic sheet over
  their footprint, so they compress but do not slide, and spring back. Each vertex has
  a zero-length tether to its rest position, a foundation of ``glue`` times the base
  shear of a bonded block, ``k = 3 mu / H`` per mm^2 of footprint
  (``solver.base_shear_stiffness``: a column bonded at its base and free at its top,
  loaded through its height, shears as a parabola whose mean is held by ``3 mu / H``).
  A rigid shift of a block is held by ``k`` times its footprint, a turn by ``k`` times
  its polar moment (tested), and a push into a glued strip decays over ``H sqrt(2 (1 +
  nu) / 3)``, 47 mm (tested): blocks two decay lengths across still move a little as a
  whole. Until this round the tether was a third of that (``mu / H``) because the full
  value folded the 10 mm gap drag; the fold came from the untangling passes stopping
  before the floor and contacts were satisfied, and from the floor at ``det F = 0.25``
  (see Motion and ``j_min``).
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
  turning counts), 3 iterations, then untangling passes (floor and contact only): at
  least 2, and more (up to ``max_untangle``, 8) while a pass still found a triangle
  below the floor or a vertex deeper than ``SKIN`` in a contact; after each move 5
  substeps with the robot still; velocity damping 0.1 per substep.
- The densification floor ``det F >= j_min = 0.4``: with the bonded glue the blocks
  no longer get out of the way as wholes, so the foam beside the robot in the 10 mm gap
  is crushed harder; at 0.25 half of 12 random walks through the gap (off centre,
  turning) folded or flung a vertex (aborted), at 0.4 none (measured; 0.4 is the
  engine's robustness limit, not a measured property of the foam: real foam densifies
  below about a fifth of its volume).
- Only blocks near the robot's swept disc, not yet back at rest, or touching those
  are simulated; a block away from the robot within 0.05 mm of rest is put exactly at
  rest and sleeps.

Limits
------
- Self-contact tests boundary vertices against the skin triangles only: a vertex that
  crosses a skin triangle crushed thin within one iteration is not caught. With the
  old glue the 10 mm gap drag left boundary vertices up to 2.7 mm inside their own
  block; with the bonded glue and untangling to convergence, 0.0 mm. It costs 6-20 %
  of the paper path's physics.
- Bonded blocks still shift as wholes by a part of the dent (decay length 47 mm): in
  the quick scenario block L (75 mm wide, at the map's edge) moves up to 9 mm past
  the edge (18 mm with the old glue), where the camera does not see it: camera vs
  ``compressed_mm2`` 0.977 on the quick gap path (0.999 against the foam in view).
- Nothing limits how far foam caught ahead of a flat front is carried: up to 150 mm in
  the gap drag, 97 mm in passage 3 of the paper path open loop (real foam would tear or
  tuck under).
- The robot moves at most ``max_travel`` (1 mm) per 20 ms substep, 50 mm/s: a faster
  ``max_speed`` (the default 0.1 m/s) takes the substeps it needs for contact, and the
  simulated time follows from them; a slower one is honoured (``move``'s ``duration``).
- The reaction after a move (5 settle substeps) is about 2 N below equilibrium at a
  10 mm full-width push (17.7 N against 19.6 N after 400 more substeps).

numba
-----
Hot loops are ``@numba.njit(cache=True)``. The cache is per module: a change to a kernel
in ``contact.py`` or ``constraints.py`` is not seen by a cached caller in
``solver.py`` (numba does not track cross-module dependencies); delete
``__pycache__`` after editing kernels. Set ``NUMBA_CACHE_DIR`` to a writable folder
where the package folder is read-only.
"""

from grc.backends.sim.xpbd.mesh import BlockMesh, Mesh, build_mesh, mesh_block
from grc.backends.sim.xpbd.solver import FoamMaterial, XpbdFoam, XpbdSettings

__all__ = ["BlockMesh", "FoamMaterial", "Mesh", "XpbdFoam", "XpbdSettings", "build_mesh", "mesh_block"]
