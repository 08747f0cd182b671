# The fountain's schedule (the demo): the field's pull weakens and recovers, gravity eases off and
# returns, and the arch turns slowly about the vertical axis through the obstacle, so the falling
# stream sweeps around it.
loop: true
period: 12.0
steps:
  - {time: 0.0, set: {blend: 0.7, k: 6.0}}
  - {time: 4.0, set: {blend: 0.4}}
  - {time: 8.0, set: {k: 4.5, blend: 0.7}}
curve_animation:
  points: [[0.0, 1.3, 0.0], [0.0, 2.5, 0.0], [0.7, 3.1, 0.0], [1.5, 2.7, 0.0], [1.6, 1.8, 0.0], [1.1, 1.1, 0.0]]
  axis: [0.0, 1.0, 0.0]
  center: [0.0, 0.0, 0.0]
  angular_speed: 0.3
  update_rate: 5.0
