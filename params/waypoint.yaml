# Parameters of `ros2 run phantom waypoint` (ROS 2 params layout): the package's defaults, read
# from share/phantom/params/ before any --params-file. Every key is optional; a file of yours
# overrides only the keys it names. Variant and conditioning come from the model's metadata.
# Waypoints arrive as nav_msgs/Path on /phantom/waypoints or a PoseStamped on /goal_pose, in
# odom_frame.
waypoint:
  ros__parameters:
    model_dir: waypoint            # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    stamped_cmd_vel: false
    tolerance_m: 0.3               # a waypoint counts as reached within this distance
    odom_frame: odom
    base_frame: base_link
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
      required_inputs: [odom]      # the waypoint policy reads odometry only
