#!/usr/bin/env python3
"""A robot with something wrong, for `phantom doctor`: rclpy on Fast DDS, in its own process.

Publishes the Livox cloud at 10 Hz with current stamps (healthy), odometry at 5 Hz instead of
50 with stamps 3 s in the past (too slow, clocks disagree), no IMU at all (missing), and
subscribes /cmd_vel as TwistStamped (a base that expects stamped commands). While publishing,
runs the doctor command given after `--` and writes its stdout, stderr and exit code as JSON.
argv: OUT_JSON -- DOCTOR_COMMAND...
ROS_DOMAIN_ID comes from the environment (the Rust test sets it).
"""
import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField

N_POINTS = 2_000  # the doctor checks rate and stamps, not content: small clouds are enough


def livox_cloud():
    dt = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4'), ('tag', 'u1'),
                   ('line', 'u1'), ('timestamp', '<f8')])
    pts = np.zeros(N_POINTS, dtype=dt)
    pts['x'] = np.linspace(-2, 2, N_POINTS)
    pts['z'] = 0.2
    c = PointCloud2(height=1, width=N_POINTS, is_bigendian=False, point_step=26,
                    row_step=26 * N_POINTS, is_dense=True)
    c.header.frame_id = 'livox_frame'
    f = [('x', 0, PointField.FLOAT32), ('y', 4, PointField.FLOAT32), ('z', 8, PointField.FLOAT32),
         ('intensity', 12, PointField.FLOAT32), ('tag', 16, PointField.UINT8),
         ('line', 17, PointField.UINT8), ('timestamp', 18, PointField.FLOAT64)]
    c.fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in f]
    c.data = pts.tobytes()
    return c


def set_stamp(msg, t):
    ns = int(t * 1e9)
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9


def main():
    out_path = pathlib.Path(sys.argv[1])
    cmd = sys.argv[sys.argv.index('--') + 1:]
    rclpy.init()
    node = rclpy.create_node('doctor_test_peer')
    cloud_pub = node.create_publisher(PointCloud2, '/livox/lidar', qos_profile_sensor_data)
    odom_pub = node.create_publisher(Odometry, '/dlio/odom_node/odom', qos_profile_sensor_data)
    node.create_subscription(TwistStamped, '/cmd_vel', lambda m: None,
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    cloud = livox_cloud()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    next_cloud = next_odom = time.time()
    deadline = time.time() + 60
    while proc.poll() is None and time.time() < deadline:
        now = time.time()
        if now >= next_cloud:
            set_stamp(cloud, now)
            cloud_pub.publish(cloud)
            next_cloud += 0.1
        if now >= next_odom:
            o = Odometry()
            o.header.frame_id, o.child_frame_id = 'odom', 'base_link'
            set_stamp(o, now - 3.0)
            o.pose.pose.orientation.w = 1.0
            odom_pub.publish(o)
            next_odom += 0.2
        rclpy.spin_once(node, timeout_sec=0.002)
    if proc.poll() is None:
        proc.kill()
    stdout, stderr = proc.communicate()
    out_path.write_text(json.dumps({'code': proc.returncode, 'stdout': stdout, 'stderr': stderr}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
