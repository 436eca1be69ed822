#!/usr/bin/env python3
"""A four-wheel skid-steer in MuJoCo with real wheel-ground contact, driven like the TerraSentia:
(v, w) commands become left/right wheel speeds through the track width, velocity servos on the
wheel hinges track them, and the body moves by friction alone. Writes a bag (Python mcap writer,
rclpy serialisation) with /cmd_vel (geometry_msgs/Twist, 10 Hz) and /odom (nav_msgs/Odometry,
50 Hz, from the free joint, in the body frame). Nobody declares an effect: whatever the contact
does to (v, w) is what sysid has to find.

argv[1]: the .mcap to write; argv[2] (optional): seed. Prints a JSON summary.
--field: as the robot records it: odometry on /dlio/odom_node/odom, an IMU on /bno055/imu
(sensor_msgs/Imu, 100 Hz: MuJoCo's gyro and accelerometer on the chassis, the free joint's
orientation), rosbag2's QoS metadata on each channel. --duration S: seconds to drive (default
60). --terrain grass|asphalt|granular: the ground's contact (default grass, the flat plane of
friction 0.9 that bags/sysid_grass.mcap was recorded on; asphalt grips harder and stiffer, so
the robot skids less readily and turns slower; granular is soft and slippery and turns more
readily). Schemas carry the rosbag2 concatenated definitions (rosbags' Jazzy typestore), so viewers
such as Foxglove decode the bag.
"""
import argparse
import json
import math

import mujoco
import numpy as np
from geometry_msgs.msg import Twist
from mcap.writer import CompressionType, Writer
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Imu

R, TRACK, HALF_BASE = 0.097, 0.40, 0.17
# Contact of every geom (MuJoCo takes the larger friction of the two geoms, so wheels and
# ground share it): sliding/torsional/rolling friction and, for soft ground, solver softness.
TERRAINS = {
    "grass": 'friction="0.9 0.02 0.001"',
    "asphalt": 'friction="1.1 0.02 0.001" solref="0.005 1"',
    "granular": 'friction="0.5 0.02 0.001" solref="0.04 1" solimp="0.3 0.9 0.02"',
}
XML_TEMPLATE = f"""
<mujoco>
  <option timestep="0.002" integrator="implicitfast"/>
  <default><geom TERRAIN condim="3"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1"/>
    <body name="chassis" pos="0 0 {R + 0.02}">
      <freejoint/>
      <geom type="box" size="0.255 0.175 0.06" mass="13.0" pos="0 0 0.04"/>
      <site name="imu" pos="0 0 0.10"/>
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
  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
  </sensor>
</mujoco>
"""


def xml(terrain):
    """The model on `terrain` (a key of TERRAINS)."""
    return XML_TEMPLATE.replace("TERRAIN", TERRAINS[terrain])


XML = xml("grass")


def offered_qos(reliability):
    """rosbag2 Jazzy's `offered_qos_profiles` channel metadata for one publisher."""
    never = "    sec: 9223372036\n    nsec: 854775807\n"
    return (f"- history: unknown\n  depth: 0\n  reliability: {reliability}\n"
            f"  durability: volatile\n  deadline:\n{never}  lifespan:\n{never}"
            f"  liveliness: automatic\n  liveliness_lease_duration:\n{never}"
            "  avoid_ros_namespace_conventions: false")


def stamp(msg, ts):
    msg.header.stamp.sec, msg.header.stamp.nanosec = ts // 10**9, ts % 10**9


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("seed", nargs="?", type=int, default=1)
    ap.add_argument("--field", action="store_true")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--terrain", choices=sorted(TERRAINS), default="grass")
    args = ap.parse_args()
    out = args.out
    rng = np.random.default_rng(args.seed)
    model = mujoco.MjModel.from_xml_string(xml(args.terrain))
    data = mujoco.MjData(model)
    gyro, accel = (model.sensor(n).adr[0] for n in ("gyro", "accel"))
    odom_topic = "/dlio/odom_node/odom" if args.field else "/odom"
    t0 = 1_700_000_000_000_000_000
    duration, dt = args.duration, model.opt.timestep
    per_odom, per_cmd, per_imu = 10, 50, 5  # 50 Hz odometry, 10 Hz commands, 100 Hz IMU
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
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = data.qvel[0], data.qvel[1]
            o = Odometry()
            stamp(o, ts)
            o.header.frame_id, o.child_frame_id = "odom", "base_link"
            o.pose.pose.position.x, o.pose.pose.position.y = float(data.qpos[0]), float(data.qpos[1])
            o.pose.pose.orientation.w, o.pose.pose.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
            o.twist.twist.linear.x = float(c * vx + s * vy)
            o.twist.twist.linear.y = float(-s * vx + c * vy)
            o.twist.twist.angular.z = float(data.qvel[5])
            msgs.append((odom_topic, "nav_msgs/msg/Odometry", ts + 3_000_000, o))
    # Log-time order, as a recorder writes them.
    msgs.sort(key=lambda m: m[2])
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with open(out, "wb") as f:
        wr = Writer(f, compression=CompressionType.ZSTD)
        wr.start(profile="ros2", library="python-mcap (rosbag2 conventions)")
        schemas, channels = {}, {}
        for topic, typ, log, msg in msgs:
            if typ not in schemas:
                text, _ = typestore.generate_msgdef(typ, ros_version=2)
                schemas[typ] = wr.register_schema(name=typ, encoding="ros2msg",
                                                  data=text.encode())
            if topic not in channels:
                # As the robot records them: sensors best effort, commands reliable.
                meta = ({"offered_qos_profiles": offered_qos(
                    "reliable" if topic == "/cmd_vel" else "best_effort")}
                    if args.field else {})
                channels[topic] = wr.register_channel(topic=topic, message_encoding="cdr",
                                                      schema_id=schemas[typ], metadata=meta)
            wr.add_message(channel_id=channels[topic], log_time=log, publish_time=log,
                           data=serialize_message(msg))
        wr.finish()
    print(json.dumps({"messages": len(msgs), "final_pose": [float(x) for x in data.qpos[:2]]}))


if __name__ == "__main__":
    main()
