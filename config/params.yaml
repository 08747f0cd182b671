# Example params file: ros2 run particle_sim simulator --ros-args --params-file config/params.yaml
simulator:
  ros__parameters:
    scene: fountain
    frame_id: world
    blend: 0.3
    k: 2.5
