#!/usr/bin/env python3
"""rclpy (Fast DDS) subscriber for `phantom replay --publish`: counts the Livox clouds that
arrive whole, the Imu messages and the /clock messages, until SECONDS pass.

argv: OUT_JSON SECONDS. FASTRTPS_DEFAULT_PROFILES_FILE, if set, is the Fast DDS profile used.
"""
import json
import pathlib
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2


def main():
    out, seconds = pathlib.Path(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('replay_subscriber')
    got = {'clouds_whole': 0, 'clouds_other': 0, 'imu': 0, 'clock': 0, 'last_clock_ns': None}

    def on_cloud(c):
        if c.width == 20000 and len(c.data) == 20000 * 26:
            got['clouds_whole'] += 1
        else:
            got['clouds_other'] += 1

    def on_clock(c):
        got['clock'] += 1
        got['last_clock_ns'] = c.clock.sec * 10**9 + c.clock.nanosec
    node.create_subscription(PointCloud2, '/livox/lidar', on_cloud, qos_profile_sensor_data)
    node.create_subscription(Imu, '/bno055/imu', lambda m: got.__setitem__('imu', got['imu'] + 1), qos_profile_sensor_data)
    node.create_subscription(Clock, '/clock', on_clock, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    end = time.time() + seconds
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    out.write_text(json.dumps(got))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
