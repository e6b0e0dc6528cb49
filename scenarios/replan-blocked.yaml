# Re-planning matters: the real world nearly closes the planned passage, another stays open.
# One row of foam with two gaps. In the model both gaps are 110 mm wide for the 80 mm wide
# L-shaped robot; the straight path through the left gap is free and shorter, so the plan
# takes it. In the real world the left gap is 45 mm narrower (65 mm): every controller
# that keeps the passage must push ~7.5 mm into the foam on each side (well within the
# sim's ~20 mm limit), while the right gap stays 110 mm wide. A re-planner that sees the
# narrowed gap on the camera can go round through the right gap at no foam cost.
name: replan-blocked
description: >
  Two gaps; the real world nearly closes the planned (left) one and leaves the right one
  open. GRC can only push through; re-planning can take the other gap.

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
  - {op: narrow, between: [A, B], by: 0.045, shift: 0.000}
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
