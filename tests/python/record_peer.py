#!/usr/bin/env python3
"""Publishes known messages for the `record` node and writes what it sent as JSON.

argv: OUT_JSON. Waits until `record` subscribes, publishes 30 Imu (100 Hz), 10 Odometry and
10 Twist on /cmd_vel (reliable), then exits; the Rust test stops `record` and reads the bag.
"""
import json
import pathlib
import sys
import time

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu


def main():
    rclpy.init()
    node = rclpy.create_node('record_peer')
    imu_pub = node.create_publisher(Imu, '/bno055/imu', qos_profile_sensor_data)
    odom_pub = node.create_publisher(Odometry, '/dlio/odom_node/odom', qos_profile_sensor_data)
    cmd_pub = node.create_publisher(Twist, '/cmd_vel', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.time() + 60
    while time.time() < deadline and min(node.count_subscribers(t) for t in
                                         ('/bno055/imu', '/dlio/odom_node/odom', '/cmd_vel')) == 0:
        rclpy.spin_once(node, timeout_sec=0.1)
    time.sleep(0.5)
    sent = {'imu': [], 'odom': [], 'cmd': []}
    for i in range(30):
        m = Imu()
        m.header.stamp.sec, m.header.stamp.nanosec = 100 + i, 7
        m.header.frame_id = 'imu'
        m.angular_velocity.z = 0.01 * i
        m.orientation.w = 1.0
        imu_pub.publish(m)
        sent['imu'].append(0.01 * i)
        if i % 3 == 0:
            o = Odometry()
            o.header.stamp.sec = 100 + i
            o.child_frame_id = 'base_link'
            o.pose.pose.position.x = 0.5 * i
            odom_pub.publish(o)
            sent['odom'].append(0.5 * i)
            t = Twist()
            t.linear.x, t.angular.z = 0.1 * i, -0.2
            cmd_pub.publish(t)
            sent['cmd'].append([0.1 * i, -0.2])
        rclpy.spin_once(node, timeout_sec=0.01)
        time.sleep(0.01)
    time.sleep(1.0)
    pathlib.Path(sys.argv[1]).write_text(json.dumps(sent))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
