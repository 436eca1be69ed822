# Parameters of `ros2 run phantom under_canopy` (ROS 2 params layout): the package's defaults,
# which the node reads from share/phantom/params/ before any --params-file. Every key is
# optional; a file of yours overrides only the keys it names. Nested maps are dotted parameter
# names (-p safety.max_v_m_s:=0.8).
#
# What the model was trained with — variant, conditioning, grid size, resolution, origin and
# height bands — is read from the model's metadata, so it is not set here: -p model_dir:=X
# alone switches models. Setting one of them asserts it: a model that disagrees is refused
# at start-up with both values named.
under_canopy:
  ros__parameters:
    model_dir: phantom             # folder with encoder.onnx + decoder.onnx (under share/phantom/models if relative; LPC-Occupancy: under_canopy)
    stamped_cmd_vel: false         # geometry_msgs/TwistStamped instead of Twist on /cmd_vel
    base_frame: base_link
    publish_grid: true             # /phantom/grid after each cloud
    safety:
      max_v_m_s: 1.2
      max_omega_rad_s: 6.0
