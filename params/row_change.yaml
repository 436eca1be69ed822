# Parameters of `ros2 run phantom row_change` (ROS 2 params layout); the same keys as
# under_canopy.yaml. Every key is optional; the values below are the defaults.
row_change:
  ros__parameters:
    model_dir: row_change          # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    variant: lpc                   # lpc | vq-lpc | direct: must match the models' phantom.variant
    conditioned: false
    stamped_cmd_vel: false
    base_frame: base_link
    publish_grid: true
    grid:
      resolution_m: 0.05
      cells_x: 64
      cells_y: 64
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
