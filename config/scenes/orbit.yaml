# Point gravity only: a few particles on orbits around the centre (no obstacle, no collisions).
rate: 60.0
substeps: 16
particles: {radius: 0.05, max_count: 100, initial: 8, initial_layout: orbits}
effects:
  gravity: {k: 1.0, softening: 0.0, center: [0.0, 0.0, 0.0]}
