# The original program's scene, tuned to look like a fountain. What you should see: particles leave
# the small generator just above the grey obstacle, are caught by the field's jet, rise along it, follow
# its arch over to the right and fall back onto the obstacle, which they coat (gravity k/r^2 pulls toward
# its centre; collisions with e = 0.8 damp the bounces; a few circle round below it). At 9 s about 36 % coat
# the obstacle, 62 % ride the jet and the arch (test_scene.py). Everything stays bound: the field's 1 m/s is
# below escape speed (sqrt(2k/r) = 1.9 m/s at the top of the arch, r = 3.2). Particles retire after 20 s.
rate: 30.0
substeps: 2
seed: 0
particles: {radius: 0.05, mass: 1.0, max_count: 2000}
obstacle: {center: [0.0, 0.0, 0.0], radius: 1.0}
effects:
  generator: {center: [0.0, 1.35, 0.0], radius: 0.25, rate: 60.0, speed: 0.3, sampling: uniform, lifetime: 20.0}
  gravity: {k: 6.0, softening: 0.001}
  field:
    curve: [[0.0, 1.3, 0.0], [0.0, 2.5, 0.0], [0.7, 3.1, 0.0], [1.5, 2.7, 0.0], [1.6, 1.8, 0.0], [1.1, 1.1, 0.0]]
    closed: false
    smooth: 8
    speed: 1.0
    influence: 0.6
    blend: 0.7
  collisions: {particles: true, obstacle: true, engine: fast, restitution: 0.8}
  bounds: {min: [-6.0, -6.0, -6.0], max: [6.0, 6.0, 6.0], mode: remove}
