# The curve_flow scene's schedule: the stream along the loop speeds up and slows down, and the loop
# tilts back and forth about the x axis.
loop: true
period: 16.0
steps:
  - {time: 0.0, set: {field_speed: 1.0, blend: 0.5}}
  - {time: 8.0, set: {field_speed: 2.0, blend: 0.8}}
curve_animation:
  points: [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-2.0, 0.0, 0.0], [0.0, -2.0, 0.0]]
  axis: [1.0, 0.0, 0.0]
  center: [0.0, 0.0, 0.0]
  angular_speed: 0.2
  update_rate: 5.0
