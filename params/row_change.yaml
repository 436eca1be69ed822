# Parameters of `ros2 run phantom row_change` (ROS 2 params layout); the same keys as
# under_canopy.yaml. Every key is optional (a key left out takes the node's default; the grid's
# defaults are 0.05 m, 64 × 64, origin -1.6 m).
row_change:
  ros__parameters:
    model_dir: row_change          # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    variant: lpc                   # lpc | vq-lpc | direct: must match the models' phantom.variant
    conditioned: false
    stamped_cmd_vel: false
    base_frame: base_link
    publish_grid: true
    # The geometry `phantom train stage2 --task row-change` trains with; the loader refuses a
    # model whose phantom.grid.* differs. No row-change model is bundled: the trained ones
    # complete 0 of 200 row changes (README, Training), so the node stops at start-up asking
    # for one instead of driving a policy that fails.
    grid:
      resolution_m: 0.125
      cells_x: 24
      cells_y: 24
      origin_x_m: -1.5
      origin_y_m: -1.5
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
