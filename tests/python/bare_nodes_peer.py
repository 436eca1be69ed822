#!/usr/bin/env python3
"""Starts `record` or `twin` bare (no arguments, as `ros2 run phantom <node>` does) from the
installed prefix and checks it does its job against rclpy on Fast DDS.

argv: OUT_JSON MODE WORKDIR. MODE `record`: publishes IMU, odometry and cmd_vel for 2 s, stops
the recorder with SIGINT, then reads every bag it wrote in WORKDIR with the mcap +
mcap-ros2-support reader and with rosbags; writes the per-topic counts each reader decoded.
MODE `twin`: commands 0.4 m/s forward for 3 s and records the odometry the twin publishes.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import rclpy
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu


def stop(proc):
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        return 'timeout'


def read_bags(workdir):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    counts_mcap, counts_rosbags, files = {}, {}, sorted(str(p) for p in pathlib.Path(workdir).glob('*.mcap'))
    for f in files:
        with open(f, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, _, _ in reader.iter_decoded_messages():
                counts_mcap[channel.topic] = counts_mcap.get(channel.topic, 0) + 1
        with AnyReader([pathlib.Path(f)]) as r:
            for conn, _, raw in r.messages():
                r.deserialize(raw, conn.msgtype)
                counts_rosbags[conn.topic] = counts_rosbags.get(conn.topic, 0) + 1
    return {'files': files, 'mcap': counts_mcap, 'rosbags': counts_rosbags}


def main():
    out, mode, workdir = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    exe = pathlib.Path(get_package_prefix('phantom')) / 'lib' / 'phantom' / mode
    stderr = out.with_suffix('.stderr')
    proc = subprocess.Popen([str(exe)], cwd=workdir, stderr=open(stderr, 'w'),
                            stdout=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('bare_nodes_peer')
    rel = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    result = {'mode': mode, 'exe': str(exe)}
    if mode == 'record':
        imu_pub = node.create_publisher(Imu, '/bno055/imu', qos_profile_sensor_data)
        odom_pub = node.create_publisher(Odometry, '/dlio/odom_node/odom', qos_profile_sensor_data)
        cmd_pub = node.create_publisher(Twist, '/cmd_vel', rel)
        deadline = time.time() + 60
        while time.time() < deadline and min(node.count_subscribers(t) for t in
                                             ('/bno055/imu', '/dlio/odom_node/odom', '/cmd_vel')) == 0:
            rclpy.spin_once(node, timeout_sec=0.1)
        time.sleep(0.5)
        sent = {'/bno055/imu': 0, '/dlio/odom_node/odom': 0, '/cmd_vel': 0}
        start = time.time()
        k = 0
        while time.time() - start < 2.0:
            m = Imu()
            m.header.stamp = node.get_clock().now().to_msg()
            m.orientation.w = 1.0
            imu_pub.publish(m)
            sent['/bno055/imu'] += 1
            if k % 5 == 0:
                o = Odometry()
                o.header.stamp = m.header.stamp
                odom_pub.publish(o)
                sent['/dlio/odom_node/odom'] += 1
                t = Twist()
                t.linear.x = 0.1
                cmd_pub.publish(t)
                sent['/cmd_vel'] += 1
            k += 1
            rclpy.spin_once(node, timeout_sec=0.01)
        time.sleep(0.5)
        result['exit_code'] = stop(proc)
        result['sent'] = sent
        result.update(read_bags(workdir))
    else:
        odoms = []
        node.create_subscription(
            Odometry, '/dlio/odom_node/odom',
            lambda m: odoms.append([m.pose.pose.position.x, m.pose.pose.position.y]),
            qos_profile_sensor_data)
        cmd_pub = node.create_publisher(Twist, '/cmd_vel', rel)
        deadline = time.time() + 60
        while time.time() < deadline and not odoms:
            rclpy.spin_once(node, timeout_sec=0.1)
        start = time.time()
        while time.time() - start < 3.0:
            t = Twist()
            t.linear.x = 0.4
            cmd_pub.publish(t)
            rclpy.spin_once(node, timeout_sec=0.05)
        result['odom'] = odoms
        result['exit_code'] = stop(proc)
    result['stderr'] = stderr.read_text()
    out.write_text(json.dumps(result))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
