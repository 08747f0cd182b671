# A hard-sphere gas in a reflecting box: collisions only.
rate: 30.0
particles: {radius: 0.05, max_count: 4000, initial: 1000, initial_speed: 1.0}
effects:
  collisions: {particles: true, obstacle: false, engine: fast}
  bounds: {min: [-2.0, -2.0, -2.0], max: [2.0, 2.0, 2.0], mode: reflect}
