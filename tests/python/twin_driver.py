#!/usr/bin/env python3
"""Drives the `twin` node for `phantom replay --node twin`'s test (tools/tests/dds_replay_twin.rs).

argv: OUT_JSON. The twin is started without autostart: this peer waits until the twin and the
recorder subscribe to /cmd_vel and the recorder to the twin's outputs, then configures and
activates the twin (so the recording holds the twin from its first tick), and publishes Twist
on /cmd_vel (reliable) at 10 Hz for PHANTOM_DRIVE_SECONDS (default 6) with a varying speed and
yaw rate, pausing 1 s half-way so the twin's 0.5 s command timeout acts. Writes how many it sent.
"""
import json
import math
import os
import pathlib
import sys
import time

import rclpy
import ros_service
from geometry_msgs.msg import Twist
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.qos import QoSProfile, ReliabilityPolicy


def main():
    out = pathlib.Path(sys.argv[1])
    seconds = float(os.environ.get('PHANTOM_DRIVE_SECONDS', '6'))
    rclpy.init()
    node = rclpy.create_node('twin_driver')
    pub = node.create_publisher(Twist, '/cmd_vel', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.time() + 60
    while time.time() < deadline and (
            node.count_subscribers('/cmd_vel') < 2
            or min(node.count_subscribers(t) for t in
                   ('/dlio/odom_node/odom', '/bno055/imu', '/phantom/twin/status')) < 1):
        rclpy.spin_once(node, timeout_sec=0.1)
    # Discovery seen from here: give the recorder's readers time to match the twin's writers.
    end = time.time() + 1.5
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        req = ChangeState.Request(transition=Transition(id=tid))
        if not ros_service.call(node, ChangeState, '/twin/change_state', req, wait=60.0).success:
            raise RuntimeError(f'twin: transition {tid} failed')
    sent, k, start = 0, 0, time.time()
    while time.time() - start < seconds:
        t = time.time() - start
        if not (seconds * 0.5 <= t < seconds * 0.5 + 1.0):
            m = Twist()
            m.linear.x = 0.4 + 0.2 * math.sin(0.3 * k)
            m.angular.z = 0.8 * math.sin(0.2 * k)
            pub.publish(m)
            sent += 1
        k += 1
        end = start + 0.1 * k
        while time.time() < end:
            rclpy.spin_once(node, timeout_sec=max(0.0, end - time.time()))
    # The last command times out in the twin: it comes to rest.
    end = time.time() + 1.0
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    out.write_text(json.dumps({'sent': sent}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
