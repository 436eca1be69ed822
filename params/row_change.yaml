# Parameters of `ros2 run phantom row_change` (ROS 2 params layout): the package's defaults,
# read from share/phantom/params/ before any --params-file; the same keys as
# under_canopy.yaml. Every key is optional; a file of yours overrides only the keys it names.
# Variant, conditioning and the grid's geometry and bands come from the model's metadata.
row_change:
  ros__parameters:
    model_dir: row_change_vq       # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    stamped_cmd_vel: false
    base_frame: base_link
    publish_grid: true
    # The maneuver's route (phantom_core::row_change_route), fixed by the first odometry pose
    # after start-up: start the node on the row's centre line, aligned with it, this far before
    # the row end; the neighbour row is on the left.
    row_change:
      row_spacing_m: 0.76          # measure it: the half circle's diameter and the goal's offset
      row_end_ahead_m: 1.0         # the start's distance to the row end (training: 1.0 ± 0.15)
      exit_past_end_m: 0.5
      goal_inside_m: 1.0
      tolerance_m: 0.25
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
