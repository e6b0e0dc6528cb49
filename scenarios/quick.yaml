# A small, fast variant of the paper scenario for CI: one row of foam with one
# narrowed, offset passage, a short path, two repetitions. Exercises every part.
name: quick
description: One narrowed and offset passage; a short path; for CI and smoke tests.

map: {width: 0.24, height: 0.26, cell: 0.005}

materials:
  foam: {sensitivity: 1.0}

blocks:
  - {name: L, rect: [0.000, 0.090, 0.075, 0.060]}
  - {name: R, rect: [0.165, 0.090, 0.075, 0.060]}

start: [0.120, 0.025, 0.0]
goal: [0.120, 0.190, 0.0]

planner: {headings: 16, w: 0.5}

perturbations:
  - {op: narrow, between: [L, R], by: 0.004, shift: 0.010}
  - {op: jitter, blocks: [L, R], amplitude: 0.0015, seed: 3}
  - {op: stiffness, blocks: [R], factor: 1.2}

passages:
  - {name: passage 1, region: [0.0, 0.030, 0.24, 0.170]}

camera: {px_per_mm: 1.0, noise_std: 4.0}

experiment:
  runs: 2
  seed: 7
  controllers:
    - {name: open-loop, kind: open_loop}
    - {name: grc-zero-step, kind: grc, lookahead: 0}
    - {name: grc-one-step, kind: grc, lookahead: 1}
    - {name: grc-zero-step-damped, kind: grc_damped, lookahead: 0}
