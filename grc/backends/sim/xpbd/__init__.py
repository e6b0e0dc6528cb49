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
  through itself).
- The glue (``FoamMaterial.glue``): the real blocks are glued to an acrylic sheet, so
  they compress but do not shift, and spring back. Each vertex has a zero-length
  tether to its rest position, a foundation of stiffness ``glue * mu / H`` per mm^2 of
  footprint. Its scale: a layer of height ``H`` glued at its base and sheared with a
  free top has a parabolic displacement profile whose mean is held by ``3 mu / H`` per
  unit area (the thin-layer limit). That parabola is the least shear energy any
  profile with a still base and a free top has for a given mean, so ``3 mu / H`` is
  the *softest* foundation a base-glued block can have (a flatter profile, all the
  shear near the base, is stiffer), not an upper bound. The default ``glue = 1`` is
  softer than that: it adds 20-30 % to a full-width push at 10 mm and makes a dent
  recover to < 1 mm once the robot leaves, which a friction model of the glue cannot
  (friction holds a dent where it is), but it lets a block shift as a whole (Limits).
  With ``glue = 3`` (``2.5``) the 10 mm gap drag folds: triangles invert where the
  robot's front corner drags the block's surface along its side, and 34 (21) mm stay
  folded; 2 leaves one triangle inverted in passing, then recovers.
  The bonded value ``glue = 3`` (``solver.base_shear_stiffness``: derivation, rigid
  shift and turn energies and the 47 mm decay length of a push, all tested) was tried
  as the default and not kept. What it moved: the gap drag stays sound once the
  untangling passes run until the floor and contacts find nothing (``max_untangle`` 8,
  tested; two passes fold it); the outer quarter of a block in the gap drag moves 55
  mm at most, 12.6 mm on average (73 and 22 mm at ``glue = 1``); block L of the quick
  scenario goes 9-10 mm past the map's edge (18), camera vs ``compressed_mm2`` 0.96 on
  its planned path (0.78), 0.975 on the quick gap path (0.86); the paper path's
  correlation 0.9986 (0.992), deep 0.9996 (0.9985); paper.yaml cost vs open loop 0.796
  zero-step, 0.583 one-step. But random walks through the 10 mm gap (off centre,
  turning) fold or fling a vertex: 6 of 12 at ``j_min`` 0.25 and 8 passes, 0 of 12
  at ``j_min`` 0.4, and then 3 of 40 at 8 passes, and hypothesis found a mild walk
  (3 mm off centre, 0.14 rad) that fails even at 16 passes and ``j_min`` 0.4; at
  ``glue = 1`` 0 of 120 fail. The blocks held in place are crushed harder beside the
  robot, at the floor, where the Gauss-Seidel contact and floor passes do not always
  find a consistent state. So ``glue = 1`` stays until the contact solve is robust
  there (a densification energy instead of the hard floor is the next thing to try).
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
  turning counts), 3 iterations plus 2 untangling passes (floor and contact only);
  after each move 5 substeps with the robot still; velocity damping 0.1 per substep.
- Only blocks near the robot's swept disc, not yet back at rest, or touching those
  are simulated; a block away from the robot within 0.05 mm of rest is put exactly at
  rest and sleeps.

Limits
------
- Self-contact tests boundary vertices against the skin triangles only: a vertex that
  crosses a skin triangle crushed thin within one iteration is not caught. In the 10 mm
  gap drag boundary vertices still end up to 2.7 mm inside their own block (5 of 44
  moves; 3.6 mm and 8 of 44 without self-contact); in 120 random walks through that gap
  (10 mm off centre, turned up to 0.3 rad) 523 of 5,400 moves had an outline crossing
  itself (886 without), slivers between edges two apart (an accordion), and every walk
  recovered (without self-contact one stayed folded, 53 mm). It costs 6-20 % of the
  paper path's physics.
- The glue (``glue = 1``) lets a block shift as a whole: pushed 23 mm at its side,
  block L of the quick scenario moves up to 18 mm at its far side, past the map's edge,
  where the camera does not see it (camera vs ``compressed_mm2`` 0.86 on that path,
  0.999 against the foam in view). ``glue = 3`` (the thin-layer foundation, which is
  the softest a base-glued layer can be, see ``FoamMaterial``) gives 0.976 there but
  folds the 10 mm gap drag (34 mm left, inverted triangles); 2 leaves a triangle
  inverted in passing.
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
