# deep: the paper map with passage 3's gap C1-C2 crushed to 15 mm (see perturbations), for a
# foam model that can be crushed (backend.sim.model: xpbd). Otherwise the paper's.
# The paper's foam test environment (Section IV), from the seed authors' planner:
# 84 x 116 cells of 5 mm, eight foam blocks in three rows, an L-shaped robot going from
# the bottom edge to the top. The real environment narrows and offsets each passage,
# each more than the one before, and alters every block's shape a little; every
# passage stays passable (the topology does not change).
name: deep
description: >
  Foam test environment of "Improving Path Execution in Deformable Environments Using
  Reactive Cost-space Control": three rows of foam blocks, three high-cost passages.

map: {width: 0.42, height: 0.58, cell: 0.005}

materials:
  foam: {sensitivity: 1.0, deformability: 1.0, stiffness: 1.0, damping: 1.0}

# Half-open cell rectangles [x0, x0+w) x [y0, y0+h), h = 16, as metres [x0, y0, w, h].
blocks:
  - {name: A1, rect: [0.000, 0.085, 0.080, 0.080]}
  - {name: A2, rect: [0.150, 0.085, 0.100, 0.080]}
  - {name: A3, rect: [0.340, 0.085, 0.080, 0.080]}
  - {name: B1, rect: [0.000, 0.250, 0.175, 0.080]}
  - {name: B2, rect: [0.245, 0.250, 0.175, 0.080]}
  - {name: C1, rect: [0.000, 0.415, 0.080, 0.080]}
  - {name: C2, rect: [0.170, 0.415, 0.100, 0.080]}
  - {name: C3, rect: [0.340, 0.415, 0.080, 0.080]}

robot:
  # An 8 cm square with one 4 cm quadrant removed, robot frame, metres.
  footprint: [[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020], [-0.055, 0.020]]

# The seed authors start at cell (42, 5), where the robot's top edge is flush with A2's
# lower edge; with the real blocks' shapes altered by up to 2 mm it would start inside
# the foam and the reference frames would miss the foam it hides. One cell lower:
start: [0.210, 0.020, 0.0]   # cell (42, 4), heading 0
goal: [0.210, 0.520, 0.0]    # cell (42, 104), heading 0

planner: {headings: 16, w: 0.5, heading_weight: 1.0}

perturbations:
  # Passage 1 (row A): both gaps 16 mm narrower (8 mm a side).
  - {op: narrow, between: [A1, A2], by: 0.016, shift: 0.000}
  - {op: narrow, between: [A2, A3], by: 0.016, shift: 0.000}
  # Passage 2 (row B): 6 mm narrower and offset 12 mm (15 mm on one side).
  - {op: narrow, between: [B1, B2], by: 0.006, shift: 0.012}
  # Passage 3 (row C): 10 mm narrower and offset 12 mm (17 mm on one side).
  # DEEP: the real gap C1-C2 is 15 mm instead of the planned 90 mm, its centre moved
  # 10 mm towards C2 (to x = 135 mm, where the planned path puts the robot's centre):
  # the 80 mm robot must crush 32.5 mm into each side (41 % of C1's 80 mm width).
  - {op: narrow, between: [C1, C2], by: 0.075, shift: 0.010}
  - {op: narrow, between: [C2, C3], by: 0.010, shift: 0.012}
  # Every block's shape slightly altered.
  - {op: jitter, blocks: [A1, A2, A3, B1, B2, C1, C2, C3], amplitude: 0.002, seed: 11}

# Each row of blocks, 2 cm either side: where the robot's reference point is while it
# pushes through that row's gap.
passages:
  - {name: passage 1, region: [0.0, 0.065, 0.42, 0.185]}
  - {name: passage 2, region: [0.0, 0.230, 0.42, 0.350]}
  - {name: passage 3, region: [0.0, 0.395, 0.42, 0.515]}

camera: {px_per_mm: 1.0, noise_std: 4.0}

backend:
  name: sim
  sim: {model: xpbd}

experiment:
  runs: 10
  seed: 2016
  controllers:
    - {name: open-loop, kind: open_loop}
    - {name: grc-zero-step, kind: grc, lookahead: 0}
    - {name: grc-one-step, kind: grc, lookahead: 1}
    - {name: grc-zero-step-damped, kind: grc_damped, lookahead: 0}
