# The fountain at scale: room for 100 000 particles. A larger generator (radius 1 m) emits 10 000
# particles per second that live 10 s, so up to 100 000 are alive at once; they rise along the jet,
# follow the arch and rain back onto the obstacle. For `python -m particle_sim.bench.scale`.
rate: 30.0
substeps: 2
seed: 0
particles: {radius: 0.02, mass: 1.0, max_count: 100000}
obstacle: {center: [0.0, 0.0, 0.0], radius: 2.0}
effects:
  generator: {center: [0.0, 3.2, 0.0], radius: 1.0, rate: 10000.0, speed: 0.3, sampling: uniform, lifetime: 10.0}
  gravity: {k: 12.0, softening: 0.001}
  field:
    curve: [[0.0, 3.0, 0.0], [0.0, 5.0, 0.0], [1.4, 6.2, 0.0], [3.0, 5.4, 0.0], [3.2, 3.6, 0.0], [2.2, 2.2, 0.0]]
    closed: false
    smooth: 8
    speed: 1.5
    influence: 1.2
    blend: 0.7
  collisions: {particles: true, obstacle: true, engine: fast, restitution: 0.8}
  bounds: {min: [-12.0, -12.0, -12.0], max: [12.0, 12.0, 12.0], mode: remove}
