# Parameters of `ros2 run phantom waypoint` (ROS 2 params layout). Every key is optional; the
# values below are the defaults. Waypoints arrive as nav_msgs/Path on /phantom/waypoints or a
# PoseStamped on /goal_pose, in odom_frame.
waypoint:
  ros__parameters:
    model_dir: waypoint            # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative)
    variant: lpc
    conditioned: false
    stamped_cmd_vel: false
    tolerance_m: 0.3               # a waypoint counts as reached within this distance
    odom_frame: odom
    base_frame: base_link
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
      required_inputs: [odom]      # the waypoint policy reads odometry only
