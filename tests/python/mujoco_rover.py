"""The independent simulator's robot and world, shared by its two users: the open-loop bag
writer for sysid (`mujoco_skid_steer.py`) and the real-time closed-loop field
(`mujoco_field.py`). A four-wheel skid-steer in MuJoCo with real wheel-ground contact, driven
like the TerraSentia: (v, w) commands become left/right wheel speeds through the track width,
velocity servos on the wheel hinges track them, and the body moves by friction alone. Each
wheel's contact is an ellipsoid (the wheel's radius and width) on a sprung tyre: one contact
point per wheel. Nobody
declares an effect: whatever the contact does to (v, w) is what sysid has to find. Nothing here
reads or mirrors the project's twin.

Also the optional crop rows (stems as static cylinders, gaps, leaf clutter that the lidar sees
but the robot passes through) and the rosbag2-convention MCAP writer both users record with.
"""
import math

from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

R, TRACK, HALF_BASE = 0.097, 0.40, 0.17
# Each wheel hangs on a vertical spring-damper, the tyre's compliance (≈ 7 mm of sag under the
# robot's weight). A rigid four-wheel chassis on a rigid plane is statically indeterminate: while
# skid-turning it rocks onto two or three wheels (spinning in place on asphalt, all four were
# off the ground a third of the time) and loses the very friction that turns it. Sprung, 3.5 of
# the 4 wheels touch on asphalt on average, 3.9 on grass, 4 on granular ground.
TYRE_N_PER_M, TYRE_NS_PER_M = 5000, 80
# Chassis body origin above the ground at rest (before it settles on its wheels); base_link is
# the chassis' ground point, so base_link = chassis - (0, 0, CHASSIS_Z) in the body frame.
CHASSIS_Z = R + 0.02
# Contact of every geom (MuJoCo takes the larger friction of the two geoms, so wheels and
# ground share it): sliding/torsional/rolling friction and, for soft ground, solver softness.
TERRAINS = {
    "grass": 'friction="0.9 0.02 0.001"',
    "asphalt": 'friction="1.1 0.02 0.001" solref="0.005 1"',
    "granular": 'friction="0.5 0.02 0.001" solref="0.04 1" solimp="0.3 0.9 0.02"',
}
# Geom groups: 0 the world (floor, stems), 1 the robot, 2 leaves (seen, not felt).
ROBOT_GROUP, LEAF_GROUP = 1, 2
XML_TEMPLATE = f"""
<mujoco>
  <option timestep="0.002" integrator="implicitfast" GRAVITY/>
  <default><geom TERRAIN condim="3"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1"/>
    <body name="chassis" pos="0 0 {CHASSIS_Z}">
      <freejoint/>
      <geom name="chassis" type="box" size="0.255 0.175 0.06" mass="13.0" pos="0 0 0.04" GROUP/>
      <site name="imu" pos="0 0 0.10"/>
      {''.join(f'''
      <body pos="{x} {y} 0">
        <joint name="{n}_tyre" type="slide" axis="0 0 1" stiffness="{TYRE_N_PER_M}" damping="{TYRE_NS_PER_M}"/>
        <joint name="{n}" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom name="wheel_{n}" type="ellipsoid" size="{R} 0.03 {R}" mass="0.4" GROUP/>
      </body>''' for n, x, y in [("fl", HALF_BASE, TRACK / 2), ("rl", -HALF_BASE, TRACK / 2),
                                 ("fr", HALF_BASE, -TRACK / 2), ("rr", -HALF_BASE, -TRACK / 2)])}
    </body>
    WORLD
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


def gravity(slope_deg=0.0, downhill_deg=0.0, g=9.81):
    """MJCF `gravity` attribute of a plane tilted by `slope_deg`, downhill toward the world
    direction `downhill_deg` (0 = +x, 90 = +y): the floor stays z = 0 and gravity leans, which
    is the same contact problem as a tilted floor under upright gravity. Empty when flat."""
    if slope_deg == 0.0:
        return ""
    a, d = math.radians(slope_deg), math.radians(downhill_deg)
    gx, gy, gz = g * math.sin(a) * math.cos(d), g * math.sin(a) * math.sin(d), -g * math.cos(a)
    return f'gravity="{gx:.6f} {gy:.6f} {gz:.6f}"'


def xml(terrain, world="", slope_deg=0.0, downhill_deg=0.0):
    """The model on `terrain` (a key of TERRAINS), with extra world geoms `world` (MJCF), on a
    side slope of `slope_deg` falling toward `downhill_deg` ([`gravity`])."""
    return (XML_TEMPLATE.replace("TERRAIN", TERRAINS[terrain])
            .replace(" GRAVITY", (" " + gravity(slope_deg, downhill_deg)).rstrip())
            .replace(" GROUP", f' group="{ROBOT_GROUP}"').replace("WORLD", world))


def wheel_speeds(v, w):
    """Wheel angular speeds [fl, rl, fr, rr] (rad/s) for body command (v m/s, w rad/s), as the
    rover's base turns (v, w) into left and right tracks."""
    wl, wr = (v - w * TRACK / 2) / R, (v + w * TRACK / 2) / R
    return [wl, wl, wr, wr]


def yaw_of(q):
    """Yaw of a MuJoCo quaternion (w, x, y, z)."""
    qw, qx, qy, qz = q
    return math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def body_twist(data):
    """(v_x, v_y, w_z) of the free joint in the body's heading frame, as DLIO reports it."""
    yaw = yaw_of(data.qpos[3:7])
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = data.qvel[0], data.qvel[1]
    return c * vx + s * vy, -s * vx + c * vy, float(data.qvel[5])


def crop_rows(rng, length_m, spacing_m=0.76, rows=4, leaves=True, start_x_m=0.0, ys=None):
    """MJCF for `rows` parallel crop rows along +x from `start_x_m` for `length_m`, centred on
    y = 0 (so with an even count the robot's corridor is the middle one, centred on y = 0), or
    on the centre lines `ys` (then `spacing_m` and `rows` are unused).
    Stems: cylinders r 5-9 mm, 0.5-1.0 m tall, every 0.05-0.15 m, with gaps (a missing plant
    now and then, 0.3-0.6 m); a stem jitters ±2 cm across the row. Leaves: thin boxes at canopy
    height (0.35-0.8 m), hanging from a stem and leaning into the corridors (contype 0: the
    lidar sees them, the robot brushes through). Returns ([(x, y, bounding radius, geom MJCF)], stem
    names)."""
    parts, stems = [], []
    if ys is None:
        ys = [(i - (rows - 1) / 2) * spacing_m for i in range(rows)]
    k = 0
    for ry in ys:
        x = start_x_m + rng.uniform(0, 0.1)
        while x < start_x_m + length_m:
            if rng.random() < 0.04:
                x += rng.uniform(0.3, 0.6)
                continue
            y = ry + rng.uniform(-0.02, 0.02)
            r, h = rng.uniform(0.005, 0.009), rng.uniform(0.5, 1.0)
            name = f"stem{k}"
            stems.append(name)
            parts.append((x, y, r, f'<geom name="{name}" type="cylinder" size="{r:.4f} {h / 2:.3f}" '
                          f'pos="{x:.3f} {y:.3f} {h / 2:.3f}" rgba="0.3 0.6 0.2 1"/>'))
            if leaves:
                for _ in range(int(rng.integers(0, 3))):
                    ll = rng.uniform(0.08, 0.2)  # leaf length
                    z = rng.uniform(0.35, min(0.8, h))
                    lean = rng.uniform(0.3, 1.1)  # from the vertical
                    # Hanging from the stem at z, out toward a corridor (±y, ±0.6 rad).
                    phi = rng.choice([-1.0, 1.0]) * math.pi / 2 + rng.uniform(-0.6, 0.6)
                    u = (math.sin(lean) * math.cos(phi), math.sin(lean) * math.sin(phi),
                         -math.cos(lean))
                    cx = x + rng.uniform(-0.03, 0.03) + u[0] * ll / 2
                    cy, cz = y + u[1] * ll / 2, z + u[2] * ll / 2
                    parts.append((cx, cy, ll / 2 + 0.02,
                                  f'<geom type="box" size="0.02 0.001 {ll / 2:.3f}" '
                                  f'pos="{cx:.3f} {cy:.3f} {cz:.3f}" '
                                  f'zaxis="{u[0]:.3f} {u[1]:.3f} {u[2]:.3f}" contype="0" '
                                  f'conaffinity="0" group="{LEAF_GROUP}" rgba="0.2 0.7 0.2 1"/>'))
            k += 1
            x += rng.uniform(0.05, 0.15)
    return parts, stems


def offered_qos(reliability):
    """rosbag2 Jazzy's `offered_qos_profiles` channel metadata for one publisher."""
    never = "    sec: 9223372036\n    nsec: 854775807\n"
    return (f"- history: unknown\n  depth: 0\n  reliability: {reliability}\n"
            f"  durability: volatile\n  deadline:\n{never}  lifespan:\n{never}"
            f"  liveliness: automatic\n  liveliness_lease_duration:\n{never}"
            "  avoid_ros_namespace_conventions: false")


def stamp(msg, ts):
    """Sets `msg.header.stamp` to `ts` ns."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = ts // 10**9, ts % 10**9


class BagOut:
    """An MCAP bag with rosbag2's conventions: profile ros2, ros2msg schemas with the
    concatenated definitions (rosbags' Jazzy typestore), cdr messages, and (with `qos`) the
    `offered_qos_profiles` of each channel as the robot records them: sensors best effort,
    commands reliable. Messages must be added in log-time order."""

    def __init__(self, path, qos=True):
        self._f = open(path, "wb")
        self._w = Writer(self._f, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="python-mcap (rosbag2 conventions)")
        self._types = get_typestore(Stores.ROS2_JAZZY)
        self._schemas, self._channels, self._qos = {}, {}, qos
        self.count = 0

    def add(self, topic, typ, log_ns, data, publish_ns=None):
        """Adds serialized message `data` (cdr) of type `typ` on `topic`."""
        if typ not in self._schemas:
            text, _ = self._types.generate_msgdef(typ, ros_version=2)
            self._schemas[typ] = self._w.register_schema(name=typ, encoding="ros2msg",
                                                         data=text.encode())
        if topic not in self._channels:
            meta = ({"offered_qos_profiles": offered_qos(
                "reliable" if topic == "/cmd_vel" else "best_effort")} if self._qos else {})
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[typ],
                metadata=meta)
        self._w.add_message(channel_id=self._channels[topic], log_time=int(log_ns),
                            publish_time=int(log_ns if publish_ns is None else publish_ns),
                            data=data)
        self.count += 1

    def close(self):
        self._w.finish()
        self._f.close()


def settle(model, data, steps=500):
    """Lets the robot settle on its wheels."""
    import mujoco
    for _ in range(steps):
        mujoco.mj_step(model, data)
