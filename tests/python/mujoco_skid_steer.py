#!/usr/bin/env python3
"""The MuJoCo four-wheel skid-steer (`mujoco_rover.py`: wheel-ground contact, driven through
wheel speeds) driven open loop by a random excitation, written as a bag for `phantom sysid`
(Python mcap writer, rclpy serialisation): /cmd_vel (geometry_msgs/Twist, 10 Hz) and /odom
(nav_msgs/Odometry, 50 Hz, from the free joint, in the body frame). Nobody declares an effect:
whatever the contact does to (v, w) is what sysid has to find.

argv[1]: the .mcap to write; argv[2] (optional): seed. Prints a JSON summary.
--field: as the robot records it: odometry on /dlio/odom_node/odom, an IMU on /bno055/imu
(sensor_msgs/Imu, 100 Hz: MuJoCo's gyro and accelerometer on the chassis, the free joint's
orientation), rosbag2's QoS metadata on each channel. --duration S: seconds to drive (default
60). --terrain grass|asphalt|granular: the ground's contact (default grass, the flat plane of
friction 0.9 that bags/sysid_grass.mcap was recorded on; asphalt grips harder and stiffer, so
the robot skids less readily and turns slower; granular is soft and slippery and turns more
readily). Effects no twin candidate describes, for sysid's discovery: --slope-deg A
--downhill-deg D: the ground is a plane tilted by A degrees, falling toward the world direction
D (0 = +x, 90 = +y; a side slope pulls the robot downhill whatever it is commanded);
--gain-drift F: the wheel speeds reach (1 - F·t/T) of what the base commands at time t of a
T-second recording (a battery sagging); --odom-offset-m X: odometry reports a frame X m
ahead of the chassis centre (a lidar odometry mounted forward: v_y = X·w in turns). Schemas carry the rosbag2 concatenated definitions (rosbags' Jazzy typestore), so viewers
such as Foxglove decode the bag.
"""
import argparse
import json
import math

import mujoco
import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from mujoco_rover import TERRAINS, BagOut, body_twist, settle, stamp, wheel_speeds, xml, yaw_of


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("seed", nargs="?", type=int, default=1)
    ap.add_argument("--field", action="store_true")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--terrain", choices=sorted(TERRAINS), default="grass")
    ap.add_argument("--slope-deg", type=float, default=0.0)
    ap.add_argument("--downhill-deg", type=float, default=90.0)
    ap.add_argument("--gain-drift", type=float, default=0.0)
    ap.add_argument("--odom-offset-m", type=float, default=0.0)
    args = ap.parse_args()
    out = args.out
    rng = np.random.default_rng(args.seed)
    model = mujoco.MjModel.from_xml_string(xml(args.terrain, slope_deg=args.slope_deg,
                                               downhill_deg=args.downhill_deg))
    data = mujoco.MjData(model)
    gyro, accel = (model.sensor(n).adr[0] for n in ("gyro", "accel"))
    odom_topic = "/dlio/odom_node/odom" if args.field else "/odom"
    t0 = 1_700_000_000_000_000_000
    duration, dt = args.duration, model.opt.timestep
    per_odom, per_cmd, per_imu = 10, 50, 5  # 50 Hz odometry, 10 Hz commands, 100 Hz IMU
    n = int(round(duration / dt))
    settle(model, data)
    msgs = []
    v = w = 0.0
    hold = 0
    for k in range(n):
        t = k * dt
        if k % per_cmd == 0:
            if hold == 0:
                hold = int(rng.integers(3, 16))
                if rng.random() < 0.15:
                    v = w = 0.0
                else:
                    v, w = rng.uniform(-0.4, 1.0), rng.uniform(-1.5, 1.5)
            hold -= 1
            cv, cw = (0.0, 0.0) if 20.0 <= t < 26.0 else (v, w)
            supply = 1.0 - args.gain_drift * t / duration
            data.ctrl[:] = [supply * s for s in wheel_speeds(cv, cw)]
            tw = Twist()
            tw.linear.x, tw.angular.z = float(cv), float(cw)
            msgs.append(("/cmd_vel", "geometry_msgs/msg/Twist", t0 + int(t * 1e9), tw))
        mujoco.mj_step(model, data)
        ts = t0 + int(round((k + 1) * dt * 1e9))
        qw, qx, qy, qz = data.qpos[3:7]
        if args.field and (k + 1) % per_imu == 0:
            i = Imu()
            stamp(i, ts)
            i.header.frame_id = "imu_link"
            i.orientation.w, i.orientation.x = float(qw), float(qx)
            i.orientation.y, i.orientation.z = float(qy), float(qz)
            g, a = data.sensordata[gyro:gyro + 3], data.sensordata[accel:accel + 3]
            i.angular_velocity.x, i.angular_velocity.y, i.angular_velocity.z = map(float, g)
            i.linear_acceleration.x, i.linear_acceleration.y = float(a[0]), float(a[1])
            i.linear_acceleration.z = float(a[2])
            msgs.append(("/bno055/imu", "sensor_msgs/msg/Imu", ts + 1_000_000, i))
        if (k + 1) % per_odom == 0:
            yaw = yaw_of(data.qpos[3:7])
            o = Odometry()
            stamp(o, ts)
            o.header.frame_id, o.child_frame_id = "odom", "base_link"
            off = args.odom_offset_m
            o.pose.pose.position.x = float(data.qpos[0]) + off * math.cos(yaw)
            o.pose.pose.position.y = float(data.qpos[1]) + off * math.sin(yaw)
            o.pose.pose.orientation.w, o.pose.pose.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
            vx, vy, wz = body_twist(data)
            vy += off * wz
            o.twist.twist.linear.x, o.twist.twist.linear.y = float(vx), float(vy)
            o.twist.twist.angular.z = wz
            msgs.append((odom_topic, "nav_msgs/msg/Odometry", ts + 3_000_000, o))
    # Log-time order, as a recorder writes them.
    msgs.sort(key=lambda m: m[2])
    bag = BagOut(out, qos=args.field)
    for topic, typ, log, msg in msgs:
        bag.add(topic, typ, log, serialize_message(msg))
    bag.close()
    print(json.dumps({"messages": len(msgs), "final_pose": [float(x) for x in data.qpos[:2]]}))


if __name__ == "__main__":
    main()
