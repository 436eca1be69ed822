#!/usr/bin/env python3
"""Starts `record` or `twin` bare (no arguments, as `ros2 run phantom <node>` does) from the
installed prefix and checks it does its job against rclpy on Fast DDS.

argv: OUT_JSON MODE WORKDIR. MODE `record`: publishes IMU, odometry and cmd_vel for 2 s, stops
the recorder with SIGINT, then reads every bag it wrote in WORKDIR with the mcap +
mcap-ros2-support reader and with rosbags; writes the per-topic counts each reader decoded.
MODE `twin`: commands 0.4 m/s forward for 3 s and records the odometry the twin publishes.
MODE `under_canopy`: the ROS tools users reach for, against the bare node driving on the
peer's cloud and IMU: rcl_interfaces ListParameters, GetParameters, DescribeParameters and
SetParameters (a safety limit, and a start-up-only grid size, which must be refused with the
reason), the commands before and after the new limit, and `/diagnostics`.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import rclpy

import ros_service
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, PointCloud2

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from dds_under_canopy_peer import N_POINTS, cloud_bytes, livox_fields  # noqa: E402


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


call = ros_service.call


def value_of(v):
    from rcl_interfaces.msg import ParameterType as T
    return {T.PARAMETER_BOOL: v.bool_value, T.PARAMETER_INTEGER: v.integer_value,
            T.PARAMETER_DOUBLE: v.double_value, T.PARAMETER_STRING: v.string_value,
            T.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            T.PARAMETER_STRING_ARRAY: list(v.string_array_value)}.get(v.type)


def params_and_diagnostics(node, proc, rel):
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
    base = '/under_canopy'
    out = {}
    diags, cmds = [], []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.append(
        [{'name': s.name, 'level': int.from_bytes(s.level, 'little') if isinstance(s.level, bytes) else s.level,
          'message': s.message, 'values': {kv.key: kv.value for kv in s.values}} for s in m.status]), rel)
    node.create_subscription(Twist, '/cmd_vel', lambda m: cmds.append([time.time(), m.linear.x]), rel)
    cloud_pub = node.create_publisher(PointCloud2, '/livox/lidar', qos_profile_sensor_data)
    imu_pub = node.create_publisher(Imu, '/bno055/imu', qos_profile_sensor_data)
    blob = cloud_bytes(0)

    def drive(seconds):
        start = next_cloud = next_imu = time.time()
        while time.time() - start < seconds:
            now = time.time()
            ns = int(now * 1e9)
            if now >= next_cloud:
                c = PointCloud2(height=1, width=N_POINTS, is_bigendian=False, point_step=26,
                                row_step=26 * N_POINTS, is_dense=True, fields=livox_fields())
                c.header.frame_id = 'livox_frame'
                c.header.stamp.sec, c.header.stamp.nanosec = ns // 10**9, ns % 10**9
                c.data = blob
                cloud_pub.publish(c)
                next_cloud += 0.1
            if now >= next_imu:
                m = Imu()
                m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
                m.orientation.w = 1.0
                imu_pub.publish(m)
                next_imu += 0.01
            rclpy.spin_once(node, timeout_sec=0.002)

    listed = call(node, ListParameters, f'{base}/list_parameters', ListParameters.Request())
    out['names'] = sorted(listed.result.names)
    names = ['grid.resolution_m', 'grid.cells_x', 'model_dir', 'safety.max_v_m_s', 'grid.height_bands_m']
    got = call(node, GetParameters, f'{base}/get_parameters', GetParameters.Request(names=names))
    out['values'] = {n: value_of(v) for n, v in zip(names, got.values)}
    desc = call(node, DescribeParameters, f'{base}/describe_parameters',
                DescribeParameters.Request(names=['grid.resolution_m']))
    out['resolution_type'] = desc.descriptors[0].type if desc.descriptors else None
    drive(2.0)
    t_set = time.time()

    def set_one(name, pv):
        r = call(node, SetParameters, f'{base}/set_parameters',
                 SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
        return {'successful': r.results[0].successful, 'reason': r.results[0].reason}

    out['set_limit'] = set_one('safety.max_v_m_s', ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                                  double_value=0.3))
    out['set_cells'] = set_one('grid.cells_x', ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                              integer_value=32))
    drive(2.0)
    got = call(node, GetParameters, f'{base}/get_parameters',
               GetParameters.Request(names=['safety.max_v_m_s', 'grid.cells_x']))
    out['after'] = [value_of(v) for v in got.values]
    # Commands before the new limit, and those from 0.5 s after it (the rate limiter ramps).
    out['v_before'] = [v for t, v in cmds if t < t_set]
    out['v_after'] = [v for t, v in cmds if t > t_set + 0.5]
    out['diagnostics'] = diags
    return out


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
    elif mode == 'under_canopy':
        result.update(params_and_diagnostics(node, proc, rel))
        result['exit_code'] = stop(proc)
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
