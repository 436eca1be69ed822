# Parameters of `ros2 run phantom record` (ROS 2 params layout). Every key is optional; the
# values below are the defaults, except split_duration_s (default 0: no split). Under systemd
# the working directory is /var/lib/phantom/bags.
record:
  ros__parameters:
    output: phantom_{stamp}.mcap   # {stamp}: start time, ns; relative to the working directory
    split_size_bytes: 0            # 0: one file (a 10 Hz Livox cloud is ~5 MB/s, ~19 GB/hour)
    split_duration_s: 300.0        # a new file every 5 min, so a power cut loses at most the open one
    topics:
      /livox/lidar: sensor_msgs/msg/PointCloud2
      /bno055/imu: sensor_msgs/msg/Imu
      /dlio/odom_node/odom: nav_msgs/msg/Odometry
      /cmd_vel: geometry_msgs/msg/Twist
      /phantom/status: std_msgs/msg/String
      /phantom/waypoints: nav_msgs/msg/Path
      /goal_pose: geometry_msgs/msg/PoseStamped  # the waypoint node's goals (its replay needs them)
      /phantom/resume: std_msgs/msg/String      # the field node's resumes after a wait (its replay needs them)
      /phantom/twin/status: std_msgs/msg/String # the twin node's ticks (its replay needs them)
