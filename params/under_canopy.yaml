# Parameters of `ros2 run phantom under_canopy` (ROS 2 params layout). Every key is optional (a
# key left out takes the node's default; the grid's defaults are 0.05 m, 64 × 64, origin
# -1.6 m). Nested maps are dotted parameter names (-p grid.cells_x:=64).
under_canopy:
  ros__parameters:
    model_dir: under_canopy        # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    variant: lpc                   # lpc | vq-lpc | direct: must match the models' phantom.variant
    conditioned: false             # decoder takes the last action (LLC)
    stamped_cmd_vel: false         # geometry_msgs/TwistStamped instead of Twist on /cmd_vel
    base_frame: base_link
    publish_grid: true             # /phantom/grid after each cloud
    # The geometry the bundled model was trained on (models/under_canopy/MODEL_CARD.md); the
    # loader refuses a model whose phantom.grid.* differs.
    grid:
      resolution_m: 0.125
      cells_x: 24
      cells_y: 24
      origin_x_m: -1.5
      origin_y_m: -1.5
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
