# Re-planning should not matter: the same two gaps as replan-blocked.yaml, but the real
# world narrows *both* gaps by 36 mm (74 mm for the 80 mm wide robot): the planned gap
# costs a 3 mm push on each side, and the other gap costs as much and is longer. A
# re-planner may detect the contact ahead, but has nothing better to go to: it should
# cost what one-step GRC costs.
name: replan-control
description: >
  Two gaps; the real world narrows both alike. Re-planning has no better way to go.

map: {width: 0.42, height: 0.40, cell: 0.005}

materials:
  foam: {sensitivity: 1.0, deformability: 1.0, stiffness: 1.0, damping: 1.0}

blocks:
  - {name: A, rect: [0.000, 0.150, 0.050, 0.080]}
  - {name: B, rect: [0.160, 0.150, 0.120, 0.080]}
  - {name: C, rect: [0.390, 0.150, 0.030, 0.080]}

robot:
  footprint: [[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020], [-0.055, 0.020]]

# The footprint's centre is 15 mm left of its reference point: at x = 0.120 the robot is
# centred in the left gap (x 0.050-0.160).
start: [0.120, 0.030, 0.0]
goal: [0.120, 0.320, 0.0]

planner: {headings: 16, w: 0.5, heading_weight: 1.0}

perturbations:
  - {op: narrow, between: [A, B], by: 0.036, shift: 0.000}
  - {op: narrow, between: [B, C], by: 0.036, shift: 0.000}
  - {op: jitter, blocks: [A, B, C], amplitude: 0.0015, seed: 5}

passages:
  - {name: left gap, region: [0.000, 0.130, 0.220, 0.250]}
  - {name: right gap, region: [0.220, 0.130, 0.420, 0.250]}

camera: {px_per_mm: 1.0, noise_std: 4.0}

backend:
  name: sim

experiment:
  runs: 5
  seed: 2026
  controllers:
    - {name: open-loop, kind: open_loop}
    - {name: grc-zero-step, kind: grc, lookahead: 0}
    - {name: grc-one-step, kind: grc, lookahead: 1}
    - {name: grc-replan, kind: grc_replan, lookahead: 1}
