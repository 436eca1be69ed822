#!/usr/bin/env python3
"""Closes the loop around `waypoint` over Fast DDS: a unicycle robot in rclpy integrates the
/cmd_vel it receives (50 Hz) and publishes its pose as Odometry; the route arrives as a
nav_msgs/Path on /phantom/waypoints, then a single PoseStamped on /goal_pose.

argv: OUT_JSON EXE PARAMS (an empty PARAMS starts the node bare, as `ros2 run` does; the
environment's PHANTOM_NODE_ARGS, space-separated, are added after `--ros-args`;
PHANTOM_PEER_SECONDS caps the run, default 40 s; PHANTOM_PEER_REPUBLISH_S, if set, republishes
the unchanged path every that many seconds until the goal is sent, as planners do). Records the
trajectory, the commands and /phantom/status.
"""
import json
import os
import math
import pathlib
import signal
import subprocess
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry, Path
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

ROUTE = [(2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
GOAL = (0.0, 0.0)


def main():
    out, exe, params = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    extra = os.environ.get('PHANTOM_NODE_ARGS', '').split()
    cmdline = [exe, '--ros-args'] + (['--params-file', params] if params else []) + extra
    proc = subprocess.Popen(cmdline, stderr=open(out.with_suffix('.stderr'), 'w'))
    rclpy.init()
    node = rclpy.create_node('waypoint_robot')
    rel = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    odom_pub = node.create_publisher(Odometry, '/dlio/odom_node/odom', qos_profile_sensor_data)
    path_pub = node.create_publisher(Path, '/phantom/waypoints', rel)
    goal_pub = node.create_publisher(PoseStamped, '/goal_pose', rel)
    cmd = [0.0, 0.0]
    statuses, traj = [], []

    def on_cmd(m):
        cmd[0], cmd[1] = m.linear.x, m.angular.z
    node.create_subscription(Twist, '/cmd_vel', on_cmd, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(String, '/phantom/status', lambda m: statuses.append(json.loads(m.data)), rel)
    deadline = time.time() + 60
    while time.time() < deadline and (node.count_subscribers('/phantom/waypoints') == 0 or
                                      node.count_publishers('/cmd_vel') == 0):
        rclpy.spin_once(node, timeout_sec=0.1)
    x = y = th = 0.0
    dt = 0.02
    sent_path = sent_goal = False
    republish_s = float(os.environ.get('PHANTOM_PEER_REPUBLISH_S', '0'))
    path_msg, path_sent_at = None, 0.0
    t_start = time.time()
    t_next = t_start
    phase_done = {}
    run_s = float(os.environ.get('PHANTOM_PEER_SECONDS', '40'))
    while time.time() - t_start < run_s:
        now = time.time()
        if now < t_next:
            rclpy.spin_once(node, timeout_sec=t_next - now)
            continue
        t_next += dt
        x += cmd[0] * math.cos(th) * dt
        y += cmd[0] * math.sin(th) * dt
        th += cmd[1] * dt
        o = Odometry()
        o.header.frame_id, o.child_frame_id = 'odom', 'base_link'
        o.header.stamp = node.get_clock().now().to_msg()
        o.pose.pose.position.x, o.pose.pose.position.y = x, y
        o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
        o.twist.twist.linear.x, o.twist.twist.angular.z = cmd[0], cmd[1]
        odom_pub.publish(o)
        traj.append([now - t_start, x, y, th, cmd[0], cmd[1]])
        if path_msg is not None and not sent_goal and republish_s > 0 and now - path_sent_at >= republish_s:
            path_pub.publish(path_msg)
            path_sent_at = now
        if not sent_path and now - t_start > 0.5:
            p = Path()
            p.header.frame_id = 'odom'
            for wx, wy in ROUTE:
                ps = PoseStamped()
                ps.header.frame_id = 'odom'
                ps.pose.position.x, ps.pose.position.y = wx, wy
                ps.pose.orientation.w = 1.0
                p.poses.append(ps)
            path_pub.publish(p)
            sent_path = True
            path_msg, path_sent_at = p, now
        last = statuses[-1].get('route', {}).get('state') if statuses else None
        if sent_path and not sent_goal and last == 'done' and 'route' not in phase_done:
            phase_done['route'] = now - t_start
            g = PoseStamped()
            g.header.frame_id = 'odom'
            g.pose.position.x, g.pose.position.y = GOAL
            g.pose.orientation.w = 1.0
            goal_pub.publish(g)
            sent_goal = True
            statuses.append({'route': {'state': 'goal-sent'}})
        if sent_goal and last == 'following':
            phase_done.setdefault('goal_following', now - t_start)
        if 'goal_following' in phase_done and last == 'done' and 'goal' not in phase_done:
            phase_done['goal'] = now - t_start
        if 'goal' in phase_done and now - t_start > phase_done['goal'] + 1.0:
            break
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = 'timeout'
    end = time.time() + 0.3
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    out.write_text(json.dumps({'statuses': statuses, 'traj': traj, 'done': phase_done, 'exit_code': code,
                               'final_cmd': cmd, 'route': ROUTE, 'goal': GOAL,
                               'stderr': out.with_suffix('.stderr').read_text()}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
