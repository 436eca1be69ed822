#!/usr/bin/env python3
"""A four-wheel skid-steer in MuJoCo with real wheel-ground contact, driven like the TerraSentia:
(v, w) commands become left/right wheel speeds through the track width, velocity servos on the
wheel hinges track them, and the body moves by friction alone. Writes a bag (Python mcap writer,
rclpy serialisation) with /cmd_vel (geometry_msgs/Twist, 10 Hz) and /odom (nav_msgs/Odometry,
50 Hz, from the free joint, in the body frame). Nobody declares an effect: whatever the contact
does to (v, w) is what sysid has to find.

argv[1]: the .mcap to write; argv[2] (optional): seed. Prints a JSON summary.
"""
import json
import math
import sys

import mujoco
import numpy as np
from geometry_msgs.msg import Twist
from mcap.writer import CompressionType, Writer
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

R, TRACK, HALF_BASE = 0.097, 0.40, 0.17
XML = f"""
<mujoco>
  <option timestep="0.002" integrator="implicitfast"/>
  <default><geom friction="0.9 0.02 0.001" condim="3"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1"/>
    <body name="chassis" pos="0 0 {R + 0.02}">
      <freejoint/>
      <geom type="box" size="0.255 0.175 0.06" mass="13.0" pos="0 0 0.04"/>
      {''.join(f'''
      <body pos="{x} {y} 0">
        <joint name="{n}" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom type="cylinder" size="{R} 0.03" euler="90 0 0" mass="0.4"/>
      </body>''' for n, x, y in [("fl", HALF_BASE, TRACK / 2), ("rl", -HALF_BASE, TRACK / 2),
                                 ("fr", HALF_BASE, -TRACK / 2), ("rr", -HALF_BASE, -TRACK / 2)])}
    </body>
  </worldbody>
  <actuator>
    {''.join(f'<velocity joint="{n}" kv="4" forcelimited="true" forcerange="-6 6"/>'
             for n in ("fl", "rl", "fr", "rr"))}
  </actuator>
</mujoco>
"""


def main():
    out = sys.argv[1]
    rng = np.random.default_rng(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    t0 = 1_700_000_000_000_000_000
    duration, dt = 60.0, model.opt.timestep
    per_odom, per_cmd = 10, 50  # 50 Hz odometry, 10 Hz commands
    n = int(round(duration / dt))
    # Let it settle on its wheels.
    for _ in range(500):
        mujoco.mj_step(model, data)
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
            wl, wr = (cv - cw * TRACK / 2) / R, (cv + cw * TRACK / 2) / R
            data.ctrl[:] = [wl, wl, wr, wr]
            tw = Twist()
            tw.linear.x, tw.angular.z = float(cv), float(cw)
            msgs.append(("/cmd_vel", "geometry_msgs/msg/Twist", t0 + int(t * 1e9), tw))
        mujoco.mj_step(model, data)
        if (k + 1) % per_odom == 0:
            ts = t0 + int(round((k + 1) * dt * 1e9))
            qw, qx, qy, qz = data.qpos[3:7]
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = data.qvel[0], data.qvel[1]
            o = Odometry()
            o.header.stamp.sec, o.header.stamp.nanosec = ts // 10**9, ts % 10**9
            o.header.frame_id, o.child_frame_id = "odom", "base_link"
            o.pose.pose.position.x, o.pose.pose.position.y = float(data.qpos[0]), float(data.qpos[1])
            o.pose.pose.orientation.w, o.pose.pose.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
            o.twist.twist.linear.x = float(c * vx + s * vy)
            o.twist.twist.linear.y = float(-s * vx + c * vy)
            o.twist.twist.angular.z = float(data.qvel[5])
            msgs.append(("/odom", "nav_msgs/msg/Odometry", ts + 3_000_000, o))
    with open(out, "wb") as f:
        wr = Writer(f, compression=CompressionType.ZSTD)
        wr.start(profile="ros2", library="python-mcap (rosbag2 conventions)")
        schemas, channels = {}, {}
        for topic, typ, log, msg in msgs:
            if typ not in schemas:
                schemas[typ] = wr.register_schema(name=typ, encoding="ros2msg", data=b"")
            if topic not in channels:
                channels[topic] = wr.register_channel(topic=topic, message_encoding="cdr",
                                                      schema_id=schemas[typ], metadata={})
            wr.add_message(channel_id=channels[topic], log_time=log, publish_time=log,
                           data=serialize_message(msg))
        wr.finish()
    print(json.dumps({"messages": len(msgs), "final_pose": [float(x) for x in data.qpos[:2]]}))


if __name__ == "__main__":
    main()
