# The seed's scene: a generator above an obstacle, point gravity toward it, a field curve, all collisions.
rate: 30.0
substeps: 2
seed: 0
particles: {radius: 0.05, mass: 1.0, max_count: 2000}
obstacle: {center: [0.0, 0.0, 0.0], radius: 1.0}
effects:
  generator: {center: [0.0, 3.0, 0.0], radius: 0.3, rate: 60.0, speed: 1.0, sampling: uniform, lifetime: 20.0}
  gravity: {k: 2.0, softening: 0.001}
  field:
    curve: [[-2.5, 1.5, 0.0], [0.0, 2.6, 0.0], [2.5, 1.5, 0.0]]
    closed: false
    smooth: 8
    speed: 1.5
    influence: 0.6
    blend: 0.2
  collisions: {particles: true, obstacle: true, engine: fast, restitution: 0.9}
  bounds: {min: [-6.0, -6.0, -6.0], max: [6.0, 6.0, 6.0], mode: remove}
