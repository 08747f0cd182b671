# The fountain's schedule (the demo): stronger and weaker gravity, more and less field pull,
# and the field curve turning about the vertical axis through the obstacle.
loop: true
period: 12.0
steps:
  - {time: 0.0, set: {blend: 0.2, k: 2.0}}
  - {time: 4.0, set: {blend: 0.6}}
  - {time: 8.0, set: {k: 0.5, blend: 0.1}}
curve_animation:
  points: [[-2.5, 1.5, 0.0], [0.0, 2.6, 0.0], [2.5, 1.5, 0.0]]
  axis: [0.0, 1.0, 0.0]
  center: [0.0, 0.0, 0.0]
  angular_speed: 0.5
  update_rate: 5.0
