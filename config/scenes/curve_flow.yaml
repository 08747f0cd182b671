# A generator feeding a closed field curve: particles are carried around the loop. No collisions.
rate: 30.0
substeps: 1
particles: {radius: 0.03, max_count: 5000}
effects:
  generator: {center: [2.0, 0.0, 0.0], radius: 0.2, rate: 100.0, speed: 0.3, lifetime: 15.0}
  field:
    curve: [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-2.0, 0.0, 0.0], [0.0, -2.0, 0.0]]
    closed: true
    smooth: 8
    speed: 1.0
    influence: 0.8
    blend: 0.5
