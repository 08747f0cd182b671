# The gas scene's schedule: elastic for 20 s, then slightly inelastic collisions (e = 0.98), so the gas
# visibly cools (the speed colours drift from green to blue); ~/reset brings it back.
loop: false
steps:
  - {time: 0.0, set: {restitution: 1.0}}
  - {time: 20.0, set: {restitution: 0.98}}
