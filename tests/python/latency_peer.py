#!/usr/bin/env python3
"""End-to-end latency: rclpy publishes a 20,000-point Livox cloud, something computes, rclpy
receives the answer. Measured for `under_canopy` (event-driven: `tick_on_cloud`) and for an
rclpy relay that only republishes the cloud's stamp, in the same run.

argv: MODE OUT_JSON [EXE PARAMS]  with MODE = relay | node | relay-worker
Latency = receive time of the /phantom/status answer naming the cloud's stamp − publish time.
150 clouds; 30 under PHANTOM_FIGURE_BUDGET=small (`phantom figures --check`: the figure's
shape, not its numbers).
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, PointCloud2, PointField
from std_msgs.msg import String

N_POINTS, CLOUDS, RATE_HZ = 20_000, 150, 10.0
if os.environ.get('PHANTOM_FIGURE_BUDGET') == 'small':
    CLOUDS = 30


def relay_worker():
    rclpy.init()
    node = rclpy.create_node('latency_relay')
    pub = node.create_publisher(String, '/phantom/status', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def on_cloud(c):
        ns = c.header.stamp.sec * 10**9 + c.header.stamp.nanosec
        pub.publish(String(data=json.dumps({'grid_stamp_ns': ns})))
    node.create_subscription(PointCloud2, '/livox/lidar', on_cloud, qos_profile_sensor_data)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


def vm_hwm_kib(pid):
    for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1])
    return None


def main():
    mode, out = sys.argv[1], pathlib.Path(sys.argv[2])
    if mode == 'relay-worker':
        return relay_worker()
    if mode == 'relay':
        proc = subprocess.Popen([sys.executable, __file__, 'relay-worker', str(out)])
    else:
        proc = subprocess.Popen([sys.argv[3], '--ros-args', '--params-file', sys.argv[4]],
                                stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('latency_source')
    cloud_pub = node.create_publisher(PointCloud2, '/livox/lidar', qos_profile_sensor_data)
    imu_pub = node.create_publisher(Imu, '/bno055/imu', qos_profile_sensor_data)
    sent, got = {}, {}

    def on_status(m):
        t = time.perf_counter()
        ns = json.loads(m.data).get('grid_stamp_ns')
        if ns in sent and ns not in got:
            got[ns] = t
    node.create_subscription(String, '/phantom/status', on_status,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    rng = np.random.default_rng(5)
    dt = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4'), ('tag', 'u1'),
                   ('line', 'u1'), ('timestamp', '<f8')])
    pts = np.zeros(N_POINTS, dtype=dt)
    pts['x'], pts['y'], pts['z'] = (rng.uniform(-1.5, 1.5, N_POINTS), rng.uniform(-1.5, 1.5, N_POINTS),
                                    rng.uniform(-0.4, 0.9, N_POINTS))
    fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in
              [('x', 0, 7), ('y', 4, 7), ('z', 8, 7), ('intensity', 12, 7), ('tag', 16, 2), ('line', 17, 2),
               ('timestamp', 18, 8)]]
    blob = pts.tobytes()
    # Discovery: wait until the answering side subscribes and publishes.
    deadline = time.time() + 60
    while time.time() < deadline and (node.count_subscribers('/livox/lidar') == 0 or
                                      node.count_publishers('/phantom/status') == 0):
        rclpy.spin_once(node, timeout_sec=0.1)
    imu = Imu()
    imu.orientation.w = 1.0
    next_t = time.perf_counter() + 1.0
    for i in range(CLOUDS + 10):
        while time.perf_counter() < next_t:
            imu.header.stamp = node.get_clock().now().to_msg()
            imu_pub.publish(imu)
            rclpy.spin_once(node, timeout_sec=0.005)
        c = PointCloud2(height=1, width=N_POINTS, fields=fields, is_bigendian=False, point_step=26,
                        row_step=26 * N_POINTS, data=blob, is_dense=True)
        now = node.get_clock().now()
        c.header.stamp = now.to_msg()
        c.header.frame_id = 'livox_frame'
        ns = now.nanoseconds
        t = time.perf_counter()
        cloud_pub.publish(c)
        if i >= 10:  # the first ten warm the path up
            sent[ns] = t
        next_t += 1.0 / RATE_HZ
    end = time.perf_counter() + 1.0
    while time.perf_counter() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    rss = vm_hwm_kib(proc.pid) if mode == 'node' else None
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
    lat = sorted((got[k] - sent[k]) * 1e3 for k in got)
    res = {'mode': mode, 'sent': len(sent), 'answered': len(lat), 'peak_rss_kib': rss,
           'p50_ms': float(np.percentile(lat, 50)) if lat else None,
           'p99_ms': float(np.percentile(lat, 99)) if lat else None}
    out.write_text(json.dumps(res))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
