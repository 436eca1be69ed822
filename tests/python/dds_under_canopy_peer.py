#!/usr/bin/env python3
"""A real ROS 2 peer for `under_canopy`: rclpy on Fast DDS, in its own process.

Finds the node through the ament index (as `ros2 run phantom under_canopy` does), starts it,
publishes a 20,000-point Livox-layout cloud at 10 Hz, Imu at 100 Hz and Odometry at 50 Hz, and
records /cmd_vel and /phantom/status. Phases: `live` (all inputs), `stale` (no cloud),
`malformed` (clouds with a wrong point_step or no `z` field), `recovered` (good clouds again),
then SIGINT. Writes everything it saw as JSON (argv: OUT_JSON CLOUD_DIR [live_s] [PARAMS];
env PHANTOM_NODE=row_change for the row-change node, with a phase without odometry).
ROS_DOMAIN_ID and AMENT_PREFIX_PATH come from the environment (the Rust test sets them).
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
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, PointCloud2, PointField
from std_msgs.msg import String

N_POINTS = 20_000
VARIANTS = 4


def livox_fields(with_z=True):
    f = [('x', 0, PointField.FLOAT32), ('y', 4, PointField.FLOAT32), ('z', 8, PointField.FLOAT32),
         ('intensity', 12, PointField.FLOAT32), ('tag', 16, PointField.UINT8),
         ('line', 17, PointField.UINT8), ('timestamp', 18, PointField.FLOAT64)]
    return [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in f if with_z or n != 'z']


def stop_node(proc, timeout_s=10):
    """SIGINT, as Ctrl-C or `ros2 launch` stop a node; its exit code, or 'timeout' (then
    killed) when it does not exit within `timeout_s`."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return 'timeout'


def cloud_bytes(k):
    """Deterministic cloud content number k: points scattered around the robot, some in rows."""
    rng = np.random.default_rng(1000 + k)
    dt = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4'), ('tag', 'u1'),
                   ('line', 'u1'), ('timestamp', '<f8')])
    pts = np.zeros(N_POINTS, dtype=dt)
    pts['x'] = rng.uniform(-1.5, 1.5, N_POINTS)
    pts['y'] = np.where(rng.random(N_POINTS) < 0.5, 0.38 + 0.05 * k, -0.38) + rng.normal(0, 0.03, N_POINTS)
    pts['z'] = rng.uniform(-0.4, 0.9, N_POINTS)
    pts['intensity'] = rng.uniform(0, 255, N_POINTS)
    pts['line'] = np.arange(N_POINTS) % 4
    pts['timestamp'] = 1.7e18 + np.arange(N_POINTS)
    assert dt.itemsize == 26
    return pts.tobytes()


def main():
    out_path, cloud_dir = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    live_s = float(sys.argv[3]) if len(sys.argv) > 3 else 6.0
    params = sys.argv[4] if len(sys.argv) > 4 else None
    blobs = [cloud_bytes(k) for k in range(VARIANTS)]
    for k, b in enumerate(blobs):
        (cloud_dir / f'cloud_{k}.bin').write_bytes(b)

    # PHANTOM_NODE=row_change runs the row-change node instead (same inputs; it also needs
    # odometry, so it gets a phase without odometry).
    node_name = os.environ.get('PHANTOM_NODE', 'under_canopy')
    exe = pathlib.Path(get_package_prefix('phantom')) / 'lib' / 'phantom' / node_name
    cmd = [str(exe), '--ros-args'] + (['--params-file', params] if params else [])
    stderr_path = out_path.with_suffix('.stderr')
    node_proc = subprocess.Popen(cmd, stderr=open(stderr_path, 'w'), stdout=subprocess.DEVNULL)

    rclpy.init()
    node = rclpy.create_node('phantom_test_peer')
    cloud_pub = node.create_publisher(PointCloud2, '/livox/lidar', qos_profile_sensor_data)
    imu_pub = node.create_publisher(Imu, '/bno055/imu', qos_profile_sensor_data)
    odom_pub = node.create_publisher(Odometry, '/dlio/odom_node/odom', qos_profile_sensor_data)
    cmds, statuses = [], []
    phase = ['discovery']
    node.create_subscription(
        Twist, '/cmd_vel',
        lambda m: cmds.append([time.time(), m.linear.x, m.angular.z, phase[0]]),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(
        String, '/phantom/status', lambda m: statuses.append([time.time(), phase[0], m.data]),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    sent_clouds = []  # [stamp_ns, variant]
    result = {'exe': str(exe), 'domain': os.environ.get('ROS_DOMAIN_ID')}

    def stamp(msg, t):
        ns = int(t * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
        return ns

    # PHANTOM_PEER_IMU_BURSTS=1: in the warm-up and live phases the IMU arrives in bursts, as a
    # USB IMU behind a busy driver does: samples (stamped when taken, every 10 ms) are held and
    # then sent together after gaps around the node's 0.1 s IMU timeout, so whether a tick sees
    # the IMU as stale depends on when exactly each receiver got the burst.
    bursts = os.environ.get('PHANTOM_PEER_IMU_BURSTS') == '1'
    burst_gaps = [0.06, 0.095, 0.105, 0.12, 0.08, 0.1, 0.11, 0.09]
    held = []

    def run_phase(name, duration, cloud_kind, odom=True):
        phase[0] = name
        start = time.time()
        next_cloud = next_imu = next_odom = start
        k = 0
        burst_k = 0
        bursty = bursts and name in ('warmup', 'live')
        while time.time() - start < duration:
            now = time.time()
            if cloud_kind and now >= next_cloud:
                c = PointCloud2(height=1, width=N_POINTS, is_bigendian=False, point_step=26,
                                row_step=26 * N_POINTS, is_dense=True)
                c.header.frame_id = 'livox_frame'
                v = k % VARIANTS
                c.fields = livox_fields(with_z=(cloud_kind != 'no_z'))
                if cloud_kind == 'bad_step':
                    c.point_step, c.row_step = 10, 10 * N_POINTS
                c.data = blobs[v]
                ns = stamp(c, now)
                cloud_pub.publish(c)
                if cloud_kind == 'good':
                    sent_clouds.append([ns, v])
                k += 1
                next_cloud += 0.1
            if now >= next_imu:
                m = Imu()
                m.header.frame_id = 'imu'
                stamp(m, now)
                m.orientation.w = 1.0
                m.linear_acceleration.z = 9.81
                if bursty:
                    held.append(m)
                else:
                    imu_pub.publish(m)
                next_imu += 0.01
            if held and (not bursty or now - (held[0].header.stamp.sec
                                              + held[0].header.stamp.nanosec * 1e-9)
                         >= burst_gaps[burst_k % len(burst_gaps)]):
                for m in held:
                    imu_pub.publish(m)
                held.clear()
                burst_k += 1
            if odom and now >= next_odom:
                o = Odometry()
                o.header.frame_id, o.child_frame_id = 'odom', 'base_link'
                stamp(o, now)
                o.pose.pose.orientation.w = 1.0
                odom_pub.publish(o)
                next_odom += 0.02
            rclpy.spin_once(node, timeout_sec=0.001)

    # Wait for the node to come up and match (it loads models first).
    deadline = time.time() + 60
    while time.time() < deadline and node.count_publishers('/cmd_vel') == 0:
        if node_proc.poll() is not None:
            break
        rclpy.spin_once(node, timeout_sec=0.1)
    result['discovered'] = node.count_publishers('/cmd_vel') > 0
    if result['discovered']:
        run_phase('warmup', 1.0, 'good')
        t0 = time.time()
        run_phase('live', live_s, 'good')
        result['live_window'] = [t0, time.time()]
        result['last_cloud_t'] = time.time()
        run_phase('stale', 1.5, None)
        if node_name == 'row_change':
            run_phase('back', 1.0, 'good')
            run_phase('no_odom', 1.5, 'good', odom=False)
        run_phase('malformed', 1.0, 'bad_step')
        run_phase('malformed_no_z', 1.0, 'no_z')
        result['alive_after_malformed'] = node_proc.poll() is None
        run_phase('recovered', 1.5, 'good')
    phase[0] = 'shutdown'
    result['alive_before_sigint'] = node_proc.poll() is None
    result['exit_code'] = stop_node(node_proc)
    end = time.time() + 0.5
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    result.update(cmds=cmds, statuses=statuses, sent_clouds=sent_clouds,
                  stderr=stderr_path.read_text())
    out_path.write_text(json.dumps(result))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
