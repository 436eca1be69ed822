#!/usr/bin/env python3
"""The independent field: the MuJoCo skid-steer of `mujoco_rover.py` on a chosen terrain,
optionally between crop rows, stepped in real time and talking to an installed node over rclpy
(Fast DDS), as the robot's drivers do. Nothing here reads the project's twin; the node knows this
world only through its topics.

Publishes (stamps: wall clock, to which the simulation clock is locked):
  /livox/lidar          PointCloud2, 10 Hz, Livox `xfer_format 0` layout (x, y, z, intensity
                        f32 at 0/4/8/12, tag u8 at 16, line u8 at 17, timestamp f64 at 18,
                        point_step 26), 20,000 rays a scan over 360° x -7°..+52° (a
                        low-discrepancy pattern rotated each scan, not the Mid-360's rosette),
                        ray-cast with mujoco.mj_multiRay, 0.45 m above base_link; a ray without
                        a return is a point at the origin, as the Livox driver publishes it
  /bno055/imu           Imu, 100 Hz: MuJoCo's gyro and accelerometer on the chassis and its
                        orientation
  /dlio/odom_node/odom  Odometry, 50 Hz, from the free joint as DLIO reports it: pose of
                        base_link in odom (the world frame: the start pose on open ground,
                        0.6 m behind it in rows), twist in the body frame; no drift
Subscribes /cmd_vel (Twist) and turns (v, w) into wheel speeds as the rover's base does; a
command older than 0.5 s stops the wheels (the base's watchdog).

Scenarios (one per run):
  --route: waypoints in odom, sent as nav_msgs/Path on /phantom/waypoints (the robot's position
    first, then the waypoints left; again twice a second until the node confirms it on
    /phantom/reference or /phantom/status, and no clock runs before); a waypoint counts as reached when the chassis centre comes
    within --tolerance of it, in order; one not reached within its time limit (4 s + its leg
    / 0.3 m/s), or skipped because a later one was reached first, is missed, and the route
    left is sent again. Random routes: --waypoints N --spacing LO HI --max-turn RAD --seed S.
    The outcome adds the cross-track error (`track_err_mean_m`, `_rms_m`, `_max_m`): the
    chassis centre's distance, at the odometry rate, to the leg being driven (from the
    waypoint before, or the start, to the next one).
    --republish-hz F: once confirmed, the route last sent is sent again unchanged at F Hz, as
    planners and waypoint managers do.
  --rows L: four crop rows of L m along +x (0.76 m apart; the robot in the middle corridor,
    starting 0.6 m before the rows); the end is reached when the chassis centre is 0.3 m past
    the rows' end; stems hit are contact episodes between any robot geom and a stem geom
    (counted once per stem per episode; an episode ends after 0.3 s without contact). Stops early when the robot leaves the corridor or
    makes no progress for 10 s.
  --rows L --corridors N: a whole field for the `field` node (`FieldLayout`): N corridors of
    L m (--row-spacing, 0.76 m), one more crop row beyond them on either side, --headland m of
    open ground past both row ends; the robot at the entry of an edge corridor, 0.6 m before
    the rows, the field on its --first-turn side. The run ends when the node's /phantom/status
    `field` member says `done` or `waiting` (an intervention: nobody here resumes it), or when
    the robot leaves the field, stands still for 20 s, or runs out of time (30 s + N·L / 0.2
    m/s + 45 s a row change). The outcome (`field` in the JSON) holds the node's account (its
    phases in order, recoveries and interventions with their reasons, each row entry and the
    corridor the robot was really in) and the simulator's (each stay in a corridor and the
    stretch of it covered, the rows driven end to end in order, stems hit by node phase).

--slope-deg A --downhill-deg D tilts the ground as `mujoco_skid_steer.py` does (the slope
recordings' world, for the NMPC in closed loop with the twin sysid identified from them).

--drive V W holds one command with no node (a check of the world itself, e.g. that stems
driven into are counted). The node is started from its installed executable (`--node PREFIX/lib/phantom/NAME`, then its
ROS arguments after `--`), as `ros2 run` does, stopped with SIGINT at the end. The run's
outcome (and any failure: the node died, never advertised /cmd_vel, never published) is
written as JSON (--json, and a one-line summary on stdout). --bag PATH records what the sim
published and the /cmd_vel it received (clouds with --bag-clouds), readable by `phantom sysid`.
"""
import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import mujoco
import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry, Path
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, PointCloud2
from std_msgs.msg import String

from dds_under_canopy_peer import livox_fields, stop_node
from mujoco_rover import (CHASSIS_Z, LEAF_GROUP, ROBOT_GROUP, TERRAINS, BagOut, body_twist,
                          crop_rows, settle, stamp, wheel_speeds, xml, yaw_of)

LIDAR_HEIGHT_M = 0.45  # above base_link (the nodes' default lidar extrinsic)
N_RAYS = 20_000
SCAN_HZ, IMU_HZ, ODOM_HZ = 10, 100, 50
CMD_TIMEOUT_S = 0.5
LIVOX_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"),
                        ("tag", "u1"), ("line", "u1"), ("timestamp", "<f8")])
assert LIVOX_DTYPE.itemsize == 26


def random_route(rng, n, spacing, max_turn):
    """n waypoints from the origin (heading 0): each leg spacing[0]..spacing[1] m long, turning
    by a uniform angle in ±max_turn from the previous leg's heading."""
    x = y = th = 0.0
    pts = []
    for _ in range(n):
        th += rng.uniform(-max_turn, max_turn)
        d = rng.uniform(*spacing)
        x, y = x + d * math.cos(th), y + d * math.sin(th)
        pts.append([round(x, 3), round(y, 3)])
    return pts


class Lidar:
    """A Mid-360-like scanner ray-cast with mj_multiRay. mj_multiRay's cost grows with every
    geom of the model it casts in (even ones its group filter skips), so the world's static
    geoms are split into small models: per 0.5 m x 0.5 m tile of the plane where the lidar may
    be and per 22.5° sector of azimuth, the floor and every geom a ray of that sector can reach
    within `range_m` from that tile. A scan casts each sector's rays in its tile's model.
    Tiles are built when first needed, by a prefetch thread ahead of the robot (the 3 x 3
    tiles around the lidar) or, failing that, by the scan itself, and dropped once far behind
    (a field's headlands and corridors would be thousands of models). Scans run in a worker
    thread: MuJoCo releases the GIL while it builds a model or casts, so the physics keeps
    stepping."""

    TILE_M, SECTORS = 0.5, 16
    KEEP_TILES, DROP_BEYOND_TILES = 48, 3

    def __init__(self, terrain, parts, range_m, rng):
        self.range_m = range_m
        self.rng = rng
        i = np.arange(N_RAYS)
        self._u = (i * 0.7548776662466927) % 1.0  # R2 low-discrepancy sequence
        self._w = (i * 0.5698402909980532) % 1.0
        self._lines = (i % 4).astype(np.uint8)
        self._floor = f'<geom name="floor" type="plane" size="50 50 0.1" {TERRAINS[terrain]}/>'
        self._parts = parts
        self._pxyr = np.array([p[:3] for p in parts], float).reshape(-1, 3)
        self._open_ground = None if parts else [self._model([])] * self.SECTORS
        self._tiles = {}  # (ix, iy) -> [(model, data, kinds) per sector]
        self._lock = threading.Lock()
        self._near = None  # the lidar's latest (x, y), for the prefetch thread
        self._closed = False
        self.scan_k = 0
        self.tiles_built = 0
        self.geoms_max = 1
        if parts:
            threading.Thread(target=self._prefetch, daemon=True, name="lidar-prefetch").start()

    def close(self):
        self._closed = True

    @classmethod
    def key(cls, x, y):
        """The tile of (x, y): x in [ix, ix + 1) tiles, y in [iy - 1/2, iy + 1/2) tiles (a
        corridor centred on y = 0 is one row of tiles)."""
        return math.floor(x / cls.TILE_M), math.floor(y / cls.TILE_M + 0.5)

    def prefetch_near(self, x, y):
        self._near = (x, y)

    def _prefetch(self):
        while not self._closed:
            near = self._near
            todo = []
            if near is not None:
                kx, ky = self.key(*near)
                todo = sorted(((kx + dx, ky + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)),
                              key=lambda k: abs(k[0] - kx) + abs(k[1] - ky))
                todo = [k for k in todo if k not in self._tiles]
            if todo:
                self._tile(todo[0])
            else:
                time.sleep(0.05)

    def _tile(self, k):
        """Tile `k`'s sector models (built now if not yet)."""
        t = self._tiles.get(k)
        if t is not None:
            return t
        t = self._sectors(k[0] * self.TILE_M, (k[1] - 0.5) * self.TILE_M)
        with self._lock:
            t = self._tiles.setdefault(k, t)
            self.tiles_built += 1
            self.geoms_max = max(self.geoms_max, max(m.ngeom for m, _, _ in t))
            if len(self._tiles) > self.KEEP_TILES and self._near is not None:
                kx, ky = self.key(*self._near)
                for far in [q for q in self._tiles if q != k and max(
                        abs(q[0] - kx), abs(q[1] - ky)) > self.DROP_BEYOND_TILES]:
                    del self._tiles[far]
        return t

    def _sectors(self, x_lo, y_lo):
        """Per sector, the parts a ray from the tile's origin box in that sector can reach."""
        x_hi, y_hi = x_lo + self.TILE_M, y_lo + self.TILE_M
        ox = np.array([x_lo, x_hi, x_lo, x_hi])
        oy = np.array([y_lo, y_lo, y_hi, y_hi])
        width = 2 * np.pi / self.SECTORS
        members = [[] for _ in range(self.SECTORS)]
        reach = self.range_m + self._pxyr[:, 2]
        cand = np.nonzero((self._pxyr[:, 0] > x_lo - reach) & (self._pxyr[:, 0] < x_hi + reach)
                          & (self._pxyr[:, 1] > y_lo - reach) & (self._pxyr[:, 1] < y_hi + reach))[0]
        for j in cand:
            p = self._parts[j]
            margin = p[2]
            dx, dy = p[0] - ox, p[1] - oy
            r = np.hypot(dx, dy)
            if r.min() > self.range_m + margin:
                continue
            near_x = min(max(p[0], x_lo), x_hi)
            near_y = min(max(p[1], y_lo), y_hi)
            if math.hypot(p[0] - near_x, p[1] - near_y) < margin + 0.01:
                sectors = range(self.SECTORS)  # at the origin box: any sector
            else:
                # Outside the (convex) origin box, the directions to the part span the angles
                # seen from the box's corners, widened by the part's size.
                ang = np.arctan2(dy, dx)
                spread = np.arcsin(np.minimum(1.0, margin / r)) + 0.01
                ref = ang[0]
                rel = (ang - ref + np.pi) % (2 * np.pi) - np.pi
                lo, hi = ref + (rel - spread).min(), ref + (rel + spread).max()
                s0, s1 = math.floor(lo / width), math.floor(hi / width)
                sectors = [s % self.SECTORS for s in range(s0, s1 + 1)]
            for s in sectors:
                members[s].append(p)
        return [self._model(mem) for mem in members]

    def _model(self, parts):
        body = "\n".join(p[3] for p in parts)
        m = mujoco.MjModel.from_xml_string(
            f"<mujoco><worldbody>{self._floor}\n{body}</worldbody></mujoco>")
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)  # geom poses, which the ray cast reads
        kinds = np.zeros(m.ngeom, np.float32)
        for g in range(m.ngeom):
            name = m.geom(g).name
            kinds[g] = 20.0 if name == "floor" else (120.0 if name.startswith("stem") else 60.0)
        return m, d, kinds

    def scan(self, origin, rot, t_ns):
        """One scan from lidar `origin` (world) with orientation `rot` (3x3, lidar → world):
        the Livox point bytes (lidar frame) and the number of returns."""
        # The pattern rotates each scan (the Mid-360's coverage fills in over time).
        k = self.scan_k
        self.scan_k += 1
        az = 2 * np.pi * ((self._u + 0.1234 * k) % 1.0)
        el = np.radians(-7.0 + 59.0 * ((self._w + 0.3141 * k) % 1.0))
        d_l = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
        d_w = d_l @ rot.T
        sector = (np.floor(np.arctan2(d_w[:, 1], d_w[:, 0]) / (2 * np.pi / self.SECTORS))
                  .astype(int) % self.SECTORS)
        self.prefetch_near(origin[0], origin[1])
        sectors = self._open_ground or self._tile(self.key(origin[0], origin[1]))
        gid = np.full(N_RAYS, -1, np.int32)
        dist = np.full(N_RAYS, -1.0)
        intensity = np.zeros(N_RAYS, np.float32)
        pnt = np.asarray(origin, float)
        for s, (m, d, kinds) in enumerate(sectors):
            idx = np.nonzero(sector == s)[0]
            if idx.size == 0:
                continue
            g = np.zeros(idx.size, np.int32)
            r = np.zeros(idx.size)
            mujoco.mj_multiRay(m, d, pnt, np.ascontiguousarray(d_w[idx]).ravel(), None, 1, -1,
                               g, r, None, idx.size, self.range_m)
            gid[idx], dist[idx] = g, r
            intensity[idx] = np.where(g >= 0, kinds[np.maximum(g, 0)], 0.0)
        hit = (gid >= 0) & (dist > 0) & (dist <= self.range_m)
        r = np.where(hit, dist + self.rng.normal(0.0, 0.02, N_RAYS), 0.0)
        pts = np.zeros(N_RAYS, LIVOX_DTYPE)
        p = d_l * r[:, None]
        pts["x"], pts["y"], pts["z"] = p[:, 0], p[:, 1], p[:, 2]
        pts["intensity"] = np.where(hit, intensity, 0.0)
        pts["line"] = self._lines
        pts["timestamp"] = t_ns + np.arange(N_RAYS) * (1e9 / SCAN_HZ / N_RAYS)
        return pts.tobytes(), int(hit.sum())


class FieldLayout:
    """A whole field (--corridors N): N corridors to drive, each between two crop rows of
    `length_m` along +x from x = 0, `spacing_m` apart, and beyond them one more row on either
    side (a field goes on past the corridors a robot is asked to drive); open ground
    (headland) beyond both row ends. The robot starts at the entry of corridor 0, an edge one,
    so that a serpentine whose first turn is `first_turn` goes into the field: corridor c's
    centre line is y = c · spacing_m for `left` (the field node's left is +y, the robot
    heading +x) and y = -c · spacing_m for `right`."""

    def __init__(self, length_m, corridors, spacing_m, first_turn, headland_m):
        self.length_m, self.corridors, self.spacing_m = length_m, corridors, spacing_m
        self.side = 1.0 if first_turn == "left" else -1.0
        self.headland_m = headland_m

    def stem_rows_y(self):
        """Centre lines of the N + 3 crop rows (margin rows included)."""
        return [self.side * (c - 0.5) * self.spacing_m for c in range(-1, self.corridors + 2)]

    def band(self, y):
        """The corridor whose centre line is nearest y (-1 and N are the margin corridors)."""
        return int(round(self.side * y / self.spacing_m))

    def off_field(self, x, y):
        """Past a headland, or beyond the margin rows' outer corridors."""
        return (x < -self.headland_m or x > self.length_m + self.headland_m
                or not -1 <= self.band(y) <= self.corridors)


class FieldTruth:
    """The simulator's own account of a field run: each stay of the chassis centre in one
    corridor's band (|y - its centre line| < spacing / 2) and the stretch of x it covered. A
    stay covering the rows from within END_TOL_M of one end to within END_TOL_M of the other
    is a row driven end to end (the field node ends a row when its grid sees the last stems
    about 0.3 m ahead)."""

    END_TOL_M = 0.5

    def __init__(self, layout):
        self.layout = layout
        self.visits, self.cur = [], None

    def update(self, t, x, y):
        c = self.layout.band(y)
        if self.cur is None or self.cur["corridor"] != c:
            self.close()
            self.cur = {"corridor": c, "t0": round(t, 2), "t1": round(t, 2),
                        "x_min": x, "x_max": x}
        else:
            cur = self.cur
            cur["x_min"], cur["x_max"], cur["t1"] = min(cur["x_min"], x), max(cur["x_max"], x), round(t, 2)

    def close(self):
        v, self.cur = self.cur, None
        if v is None:
            return
        length = self.layout.length_m
        if min(v["x_max"], length) - max(v["x_min"], 0.0) < 0.5:
            return  # a headland crossing, not a stay in the rows
        v["end_to_end"] = (v["x_min"] <= self.END_TOL_M and v["x_max"] >= length - self.END_TOL_M)
        v["x_min"], v["x_max"] = round(v["x_min"], 2), round(v["x_max"], 2)
        self.visits.append(v)

    def summary(self, planned):
        """Rows driven end to end in the serpentine's order (corridors `planned`), and the row
        changes between two of them in succession."""
        self.close()
        ends = [v["corridor"] for v in self.visits if v["end_to_end"]]
        in_order = 0
        for c in ends:
            if in_order < len(planned) and c == planned[in_order]:
                in_order += 1
        return {"visits": self.visits, "corridors_end_to_end": ends,
                "rows_end_to_end": in_order, "row_changes_ok": max(in_order - 1, 0)}


def seg_dist(p, a, b):
    """Distance from point `p` to the segment a-b (2-D)."""
    ax, ay = b[0] - a[0], b[1] - a[1]
    n2 = ax * ax + ay * ay
    t = 0.0 if n2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / n2))
    return math.dist(p, (a[0] + t * ax, a[1] + t * ay))


class Field:
    """The world: model, data, the lidar, stem bookkeeping."""

    EPISODE_GAP_S = 0.3

    def __init__(self, args, rng):
        parts, stems = [], []
        self.layout = None
        if args.rows and args.corridors:
            self.layout = FieldLayout(args.rows, args.corridors, args.row_spacing,
                                      args.first_turn, args.headland)
            parts, stems = crop_rows(rng, args.rows, leaves=not args.no_leaves,
                                     ys=self.layout.stem_rows_y())
        elif args.rows:
            parts, stems = crop_rows(rng, args.rows, leaves=not args.no_leaves)
        self.model = mujoco.MjModel.from_xml_string(
            xml(args.terrain, "\n".join(p[3] for p in parts), slope_deg=args.slope_deg,
                downhill_deg=args.downhill_deg))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = m.opt.timestep
        self.chassis = m.body("chassis").id
        self.robot_geoms = np.array([g for g in range(m.ngeom) if m.geom_group[g] == ROBOT_GROUP])
        self.stem_geoms = np.array([m.geom(n).id for n in stems], dtype=int)
        self.is_stem = np.zeros(m.ngeom, bool)
        self.is_robot = np.zeros(m.ngeom, bool)
        self.is_stem[self.stem_geoms] = True
        self.is_robot[self.robot_geoms] = True
        self.gyro, self.accel = (m.sensor(n).adr[0] for n in ("gyro", "accel"))
        self.lidar = Lidar(args.terrain, parts, args.lidar_range, np.random.default_rng(args.seed + 7))
        assert LEAF_GROUP != ROBOT_GROUP
        if args.rows:
            # Start 0.6 m before the rows, on the corridor's centre line (± a few cm, a few
            # hundredths of a radian: as a person lines the robot up), or turned off the rows
            # by --spawn-yaw.
            y0, th0 = rng.uniform(-0.03, 0.03), args.spawn_yaw + rng.uniform(-0.05, 0.05)
            self.data.qpos[0:3] = [-0.6, y0, CHASSIS_Z]
            self.data.qpos[3:7] = [math.cos(th0 / 2), 0, 0, math.sin(th0 / 2)]
            self.lidar.prefetch_near(-0.6, y0)
        settle(m, self.data)
        self.last_contact = {}
        self.hits = {}

    def contacts(self, t_s):
        """Counts contact episodes between the robot and each stem: a stem touched again after
        EPISODE_GAP_S without contact is a new hit (a scraping contact flickers step to step).
        Returns the new hits."""
        n = self.data.ncon
        if n == 0:
            return 0
        new = 0
        g = np.asarray(self.data.contact.geom[:n])
        a, b = g[:, 0], g[:, 1]
        sel = (self.is_stem[a] & self.is_robot[b]) | (self.is_stem[b] & self.is_robot[a])
        for s in set(np.where(self.is_stem[a[sel]], a[sel], b[sel]).tolist()):
            if t_s - self.last_contact.get(s, -math.inf) > self.EPISODE_GAP_S:
                self.hits[s] = self.hits.get(s, 0) + 1
                new += 1
            self.last_contact[s] = t_s
        return new

    def base_pose(self):
        """(x, y, z, quaternion wxyz) of base_link in the world (= odom)."""
        d = self.data
        rot = d.xmat[self.chassis].reshape(3, 3)
        p = d.xpos[self.chassis] - rot @ np.array([0.0, 0.0, CHASSIS_Z])
        return p, d.xquat[self.chassis].copy(), rot

    def lidar_pose(self):
        p, _, rot = self.base_pose()
        return p + rot @ np.array([0.0, 0.0, LIDAR_HEIGHT_M]), rot.copy()


def first_true(checks):
    """The outcome of the first (condition, outcome) whose condition holds, else None."""
    return next((outcome for cond, outcome in checks if cond), None)


def tail(path, n=1500):
    try:
        return open(path, errors="replace").read()[-n:]
    except OSError:
        return ""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--terrain", choices=sorted(TERRAINS), default="grass")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--route", help="waypoints as JSON [[x, y], ...] (odom)")
    ap.add_argument("--waypoints", type=int, default=0, help="a random route of N waypoints")
    ap.add_argument("--spacing", type=float, nargs=2, default=[1.5, 3.0])
    ap.add_argument("--max-turn", type=float, default=math.pi / 2)
    ap.add_argument("--tolerance", type=float, default=0.3)
    ap.add_argument("--republish-hz", type=float, default=0.0,
                    help="after the node confirms a route, send the route last sent again, "
                         "unchanged, at this rate (as planners do); 0: never")
    ap.add_argument("--rows", type=float, default=0.0, help="row length, m (0: open ground)")
    ap.add_argument("--corridors", type=int, default=0,
                    help="a whole field of N corridors (rows of --rows m) for the field node; "
                    "0: the four rows of the row scenario")
    ap.add_argument("--row-spacing", type=float, default=0.76,
                    help="the field's row spacing, m (0.70-0.82 in the issue's fields)")
    ap.add_argument("--first-turn", choices=["left", "right"], default="left",
                    help="the field node's field.first_turn: which side the field lies on")
    ap.add_argument("--headland", type=float, default=3.0,
                    help="open ground beyond either row end the robot may use, m")
    ap.add_argument("--no-leaves", action="store_true")
    ap.add_argument("--spawn-yaw", type=float, default=0.0,
                    help="rows: the robot's start heading off the rows, rad (+ = left)")
    ap.add_argument("--slope-deg", type=float, default=0.0,
                    help="the ground tilted by this many degrees (as mujoco_skid_steer.py)")
    ap.add_argument("--downhill-deg", type=float, default=90.0,
                    help="world direction the slope falls toward (0 = +x, 90 = +y)")
    ap.add_argument("--lidar-range", type=float, default=4.0,
                    help="farthest return, m (default 4; 40 on open ground)")
    ap.add_argument("--duration", type=float, default=0.0,
                    help="seconds to run (default: until the scenario ends)")
    ap.add_argument("--node", help="installed node executable to start (else: drive whatever "
                    "node is already on this ROS_DOMAIN_ID)")
    ap.add_argument("--drive", type=float, nargs=2, metavar=("V", "W"),
                    help="no node: hold this (v, w) command (a check of the world itself)")
    ap.add_argument("--node-log", help="file for the node's stderr")
    ap.add_argument("--json", help="write the outcome here")
    ap.add_argument("--bag", help="record the sim's topics and /cmd_vel into this MCAP")
    ap.add_argument("--bag-clouds", action="store_true")
    ap.add_argument("node_args", nargs=argparse.REMAINDER)
    args = ap.parse_args()
    node_args = args.node_args[1:] if args.node_args[:1] == ["--"] else args.node_args
    rng = np.random.default_rng(args.seed)
    if args.route:
        route = json.loads(args.route)
    elif args.waypoints:
        route = random_route(rng, args.waypoints, args.spacing, args.max_turn)
    else:
        route = []
    if args.corridors and not args.rows:
        ap.error("--corridors needs --rows (the rows' length)")
    if not args.rows and args.lidar_range == 4.0:
        args.lidar_range = 40.0
    field = Field(args, rng)
    result = {"terrain": args.terrain, "seed": args.seed, "route": route, "rows_m": args.rows,
              "tolerance_m": args.tolerance, "node": args.node, "node_args": node_args,
              "domain": os.environ.get("ROS_DOMAIN_ID"), "error": None}

    node_proc, log_path = None, args.node_log or ((args.json or "/tmp/mujoco_field") + ".node.log")
    rclpy.init(args=[])  # not sys.argv: the node's ROS arguments are not ours
    node = rclpy.create_node("mujoco_field")
    # Someone else on this ROS_DOMAIN_ID (another test, a robot) would drive or feed our node.
    busy_until = time.monotonic() + 1.0
    while time.monotonic() < busy_until:
        rclpy.spin_once(node, timeout_sec=0.05)
    busy = [t for t in ("/cmd_vel", "/livox/lidar", "/dlio/odom_node/odom", "/bno055/imu")
            if node.count_publishers(t) > 0]
    if busy:
        result["error"] = f"domain busy: {', '.join(busy)} already published on this ROS_DOMAIN_ID"
        return finish(args, result, node, None, log_path)
    if args.node:
        node_proc = subprocess.Popen([args.node, "--ros-args"] + node_args,
                                     stdout=subprocess.DEVNULL, stderr=open(log_path, "w"))
    cloud_pub = node.create_publisher(PointCloud2, "/livox/lidar", qos_profile_sensor_data)
    imu_pub = node.create_publisher(Imu, "/bno055/imu", qos_profile_sensor_data)
    odom_pub = node.create_publisher(Odometry, "/dlio/odom_node/odom", qos_profile_sensor_data)
    rel = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    path_pub = node.create_publisher(Path, "/phantom/waypoints", rel)
    cmd = {"v": 0.0, "w": 0.0, "t": -1e9, "n": 0, "nonzero": 0, "pending": []}

    def on_cmd(msg):
        v, w = float(msg.linear.x), float(msg.angular.z)
        if not (math.isfinite(v) and math.isfinite(w)):
            cmd["nonfinite"] = cmd.get("nonfinite", 0) + 1
            v = w = 0.0
        cmd["v"], cmd["w"], cmd["t"] = v, w, sim_t[0]
        cmd["n"] += 1
        cmd["nonzero"] += v != 0.0 or w != 0.0
        cmd["pending"].append(msg)
    sim_t = [0.0]
    node.create_subscription(Twist, "/cmd_vel", on_cmd,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    # The node has the route once it says so: nmpc_expert publishes its /phantom/reference,
    # the waypoint node's /phantom/status reports the route following (or done).
    ack = {"route": False}

    # The field node's own account (the `field` member of /phantom/status): its phases in
    # order, its recoveries and interventions with their reasons, the rows it entered.
    fstat = {"last": None, "phases": [], "recoveries": [], "interventions": [],
             "row_entries": []}

    def on_field_status(f):
        last = fstat["last"] or {}
        fstat["last"] = f
        key = (f.get("phase"), f.get("row"))
        if key != (last.get("phase"), last.get("row")):
            fstat["phases"].append([round(sim_t[0], 2), f.get("phase"), f.get("row"),
                                    f.get("reason")])
        if f.get("recoveries", 0) > last.get("recoveries", 0):
            fstat["recoveries"].append({"t_s": round(sim_t[0], 2), "reason": f.get("reason"),
                                        "row": f.get("row")})
        if f.get("interventions", 0) > last.get("interventions", 0):
            fstat["interventions"].append(dict(f.get("last_intervention") or {},
                                               t_s=round(sim_t[0], 2)))
        if f.get("row", 0) > last.get("row", 0):
            x, y = float(field.data.qpos[0]), float(field.data.qpos[1])
            fstat["row_entries"].append({"row": f["row"], "t_s": round(sim_t[0], 2),
                                         "at": [round(x, 2), round(y, 2)],
                                         "corridor": field.layout.band(y)})

    def on_status(msg):
        try:
            status = json.loads(msg.data)
            state = status.get("route", {}).get("state")
        except (ValueError, AttributeError):
            return
        ack["route"] = ack["route"] or state in ("following", "done")
        if field.layout is not None and isinstance(status.get("field"), dict):
            on_field_status(status["field"])
    node.create_subscription(Path, "/phantom/reference",
                             lambda m: ack.__setitem__("route", ack["route"] or len(m.poses) > 1),
                             rel)
    node.create_subscription(String, "/phantom/status", on_status, rel)
    stop = {"signal": None}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda n, _f: stop.__setitem__("signal", n))

    # Discovery: the node must advertise /cmd_vel (and take waypoints if there is a route).
    deadline = time.monotonic() + 90
    def ready():
        return args.drive or (node.count_publishers("/cmd_vel") > 0
                and (not route or node.count_subscribers("/phantom/waypoints") > 0))
    while time.monotonic() < deadline and not ready():
        if node_proc and node_proc.poll() is not None:
            break
        rclpy.spin_once(node, timeout_sec=0.1)
    if not ready():
        code = node_proc.poll() if node_proc else None
        result["error"] = (f"node exited with code {code} before advertising /cmd_vel"
                           if code is not None else
                           "no node advertised /cmd_vel" + (" and subscribed /phantom/waypoints"
                                                           if route else "") + " within 90 s")
        return finish(args, result, node, node_proc, log_path)

    bag = BagOut(args.bag) if args.bag else None
    m, d, dt = field.model, field.data, field.dt
    epoch0 = time.time_ns()
    mono0 = time.monotonic()

    def now_ns():
        return epoch0 + int(round(sim_t[0] * 1e9))

    last_route = {"msg": None, "t": 0.0, "republished": 0}

    def send_route(start_xy, wps):
        last_route["msg"] = (list(start_xy), list(wps))
        p = Path()
        p.header.frame_id = "odom"
        stamp(p, now_ns())
        for x, y in [start_xy] + wps:
            ps = PoseStamped()
            ps.header = p.header
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            ps.pose.orientation.w = 1.0
            p.poses.append(ps)
        path_pub.publish(p)
        if bag:
            bag.add("/phantom/waypoints", "nav_msgs/msg/Path", now_ns(), serialize_message(p))

    # Scenario state.
    wp_state = {"active": 0, "since": 0.0, "reached": [None] * len(route),
                "closest": [math.inf] * len(route), "resends": 0}
    prev_xy = [0.0, 0.0]
    last_send = 0.0
    if route:
        send_route(prev_xy, route)
    legs = [math.dist(a, b) for a, b in zip([[0.0, 0.0]] + route[:-1], route)]
    limit_s = [4.0 + leg / 0.3 for leg in legs]
    rows = {"best_x": -math.inf, "best_t": 0.0, "outcome": None}
    row_limit_s = 10.0 + args.rows / 0.3
    layout = field.layout
    if layout:
        truth = FieldTruth(layout)
        # Rows at 0.2 m/s and 45 s a row change, with 30 s to spare.
        row_limit_s = 30.0 + layout.corridors * args.rows / 0.2 + (layout.corridors - 1) * 45.0
        still = {"at": (-0.6, 0.0), "since": 0.0}
        hits_by_phase = {}
    traj, lag = [], {"max_s": 0.0, "sum": 0.0, "n": 0, "over_50ms": 0}
    track = {"sum": 0.0, "sq": 0.0, "n": 0, "max": 0.0}
    scans = {"published": 0, "skipped_busy": 0, "cast_ms": [], "returns": []}
    worker = {"thread": None, "out": None}
    per_imu, per_odom, per_scan = (int(round(1 / (h * dt))) for h in (IMU_HZ, ODOM_HZ, SCAN_HZ))
    k = 0
    done = False
    first_cmd_deadline = 15.0

    def cast(origin, rot, t_ns):
        t = time.perf_counter()
        worker["out"] = (*field.lidar.scan(origin, rot, t_ns), t_ns, time.perf_counter() - t)

    while not done:
        behind = (time.monotonic() - mono0) - k * dt
        if behind < 0:
            rclpy.spin_once(node, timeout_sec=min(-behind, 0.002))
            continue
        lag["max_s"] = max(lag["max_s"], behind)
        lag["sum"] += behind
        lag["n"] += 1
        lag["over_50ms"] += behind > 0.05
        if k % 5 == 0:
            rclpy.spin_once(node, timeout_sec=0)
            if bag:
                for msg in cmd["pending"]:
                    bag.add("/cmd_vel", "geometry_msgs/msg/Twist", now_ns(), serialize_message(msg))
            cmd["pending"].clear()
        if args.drive:
            d.ctrl[:] = wheel_speeds(*args.drive)
        else:
            stale = sim_t[0] - cmd["t"] > CMD_TIMEOUT_S
            d.ctrl[:] = wheel_speeds(0.0, 0.0) if stale else wheel_speeds(cmd["v"], cmd["w"])
        mujoco.mj_step(m, d)
        k += 1
        sim_t[0] = k * dt
        ts = now_ns()
        if field.stem_geoms.size:
            new_hits = field.contacts(sim_t[0])
            if new_hits and layout:
                phase = (fstat["last"] or {}).get("phase", "none")
                hits_by_phase[phase] = hits_by_phase.get(phase, 0) + new_hits
        if k % per_imu == 0:
            i = Imu()
            stamp(i, ts)
            i.header.frame_id = "imu_link"
            q = d.xquat[field.chassis]
            i.orientation.w, i.orientation.x, i.orientation.y, i.orientation.z = map(float, q)
            g = d.sensordata[field.gyro:field.gyro + 3]
            a = d.sensordata[field.accel:field.accel + 3]
            i.angular_velocity.x, i.angular_velocity.y, i.angular_velocity.z = map(float, g)
            i.linear_acceleration.x, i.linear_acceleration.y, i.linear_acceleration.z = map(float, a)
            imu_pub.publish(i)
            if bag:
                bag.add("/bno055/imu", "sensor_msgs/msg/Imu", ts, serialize_message(i))
        if k % per_odom == 0:
            p, q, _ = field.base_pose()
            vx, vy, wz = body_twist(d)
            o = Odometry()
            stamp(o, ts)
            o.header.frame_id, o.child_frame_id = "odom", "base_link"
            o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z = map(float, p)
            (o.pose.pose.orientation.w, o.pose.pose.orientation.x, o.pose.pose.orientation.y,
             o.pose.pose.orientation.z) = map(float, q)
            o.twist.twist.linear.x, o.twist.twist.linear.y = float(vx), float(vy)
            o.twist.twist.angular.z = wz
            odom_pub.publish(o)
            if bag:
                bag.add("/dlio/odom_node/odom", "nav_msgs/msg/Odometry", ts, serialize_message(o))
            x, y = float(p[0]), float(p[1])
            if k % (per_odom * 5) == 0:
                traj.append([round(sim_t[0], 2), round(x, 3), round(y, 3),
                             round(yaw_of(q), 3), round(cmd["v"], 3), round(cmd["w"], 3)])
            # --- scenario checks at the odometry rate ---
            if route and not ack["route"]:
                # Until the node confirms the route (a reliable writer may match late), send it
                # again twice a second, and start no waypoint's clock.
                wp_state["since"] = sim_t[0]
                if sim_t[0] - last_send >= 0.5:
                    last_send = sim_t[0]
                    send_route([x, y], route)
                    wp_state["resends_before_ack"] = wp_state.get("resends_before_ack", 0) + 1
            elif route and "ack_s" not in wp_state:
                wp_state["ack_s"] = round(sim_t[0], 2)
                last_route["t"] = sim_t[0]
            elif (route and args.republish_hz > 0 and last_route["msg"]
                  and sim_t[0] - last_route["t"] >= 1.0 / args.republish_hz):
                # As planners and waypoint managers do: the route last sent, unchanged.
                last_route["t"] = sim_t[0]
                last_route["republished"] += 1
                send_route(*last_route["msg"])
            if route:
                a_i = wp_state["active"]
                if a_i < len(route):
                    # Cross-track error: distance to the leg being driven (from the waypoint
                    # before, or the start), the tracking figure beside waypoints reached.
                    track_err = seg_dist((x, y), route[a_i - 1] if a_i else [0.0, 0.0],
                                         route[a_i])
                    track["sum"] += track_err
                    track["sq"] += track_err * track_err
                    track["n"] += 1
                    track["max"] = max(track["max"], track_err)
                for j in range(a_i, len(route)):
                    wp_state["closest"][j] = min(wp_state["closest"][j], math.dist((x, y), route[j]))
                hit = next((j for j in range(a_i, len(route))
                            if math.dist((x, y), route[j]) <= args.tolerance), None)
                resend = False
                if hit is not None:
                    for j in range(a_i, hit):
                        wp_state["reached"][j] = False
                    wp_state["reached"][hit] = round(sim_t[0], 2)
                    wp_state["active"], wp_state["since"] = hit + 1, sim_t[0]
                    resend = hit > a_i
                elif sim_t[0] - wp_state["since"] > limit_s[a_i]:
                    wp_state["reached"][a_i] = False
                    wp_state["active"], wp_state["since"] = a_i + 1, sim_t[0]
                    resend = True
                if wp_state["active"] >= len(route):
                    done = True
                elif resend:
                    wp_state["resends"] += 1
                    send_route([x, y], route[wp_state["active"]:])
            if layout:
                truth.update(sim_t[0], x, y)
                if math.dist((x, y), still["at"]) > 0.1:
                    still["at"], still["since"] = (x, y), sim_t[0]
                phase = (fstat["last"] or {}).get("phase")
                rows["outcome"] = first_true([
                    (phase == "done", "done"),
                    (phase == "waiting", "intervention"),
                    (layout.off_field(x, y), "left the field"),
                    (sim_t[0] - still["since"] > 20.0, "stalled"),
                    (sim_t[0] > row_limit_s, "time limit")])
                done = done or rows["outcome"] is not None
            elif args.rows:
                if x > rows["best_x"] + 0.1:
                    rows["best_x"], rows["best_t"] = x, sim_t[0]
                rows["outcome"] = first_true([
                    (x >= args.rows + 0.3, "end reached"),
                    (abs(y) > 0.76, "left the corridor"),
                    (sim_t[0] - rows["best_t"] > 10.0, "stalled"),
                    (sim_t[0] > row_limit_s, "time limit")])
                done = done or rows["outcome"] is not None
        if k % per_scan == 0:
            th = worker["thread"]
            if th is not None and th.is_alive():
                scans["skipped_busy"] += 1
            else:
                origin, rot = field.lidar_pose()
                worker["thread"] = threading.Thread(target=cast, args=(origin, rot, ts), daemon=True)
                worker["thread"].start()
        if worker["out"] is not None:
            data, n_ret, t_scan, cast_s = worker["out"]
            worker["out"] = None
            c = PointCloud2(height=1, width=N_RAYS, is_bigendian=False, point_step=26,
                            row_step=26 * N_RAYS, is_dense=True, fields=livox_fields())
            c.header.frame_id = "livox_frame"
            stamp(c, t_scan)
            c.data = data
            cloud_pub.publish(c)
            if bag and args.bag_clouds:
                bag.add("/livox/lidar", "sensor_msgs/msg/PointCloud2", ts, serialize_message(c), t_scan)
            scans["published"] += 1
            scans["cast_ms"].append(cast_s * 1e3)
            scans["returns"].append(n_ret)
        if args.duration and sim_t[0] >= args.duration:
            done = True
        if node_proc and k % 50 == 0 and node_proc.poll() is not None:
            result["error"] = f"node exited with code {node_proc.returncode} during the run"
            done = True
        if stop["signal"] is not None:
            result["error"] = f"interrupted (signal {stop['signal']})"
            done = True
        if route and not ack["route"] and sim_t[0] > 20.0:
            result["error"] = "the node never confirmed the route (no /phantom/reference or " \
                "route state on /phantom/status in 20 s)"
            done = True
        if sim_t[0] > first_cmd_deadline and cmd["n"] == 0 and not args.drive:
            result["error"] = f"node never published /cmd_vel in {first_cmd_deadline:.0f} s of inputs"
            done = True
    if worker["thread"] is not None:
        worker["thread"].join()
    field.lidar.close()
    if bag:
        bag.close()
    p, q, _ = field.base_pose()
    result.update(
        sim_s=round(sim_t[0], 2), wall_s=round(time.monotonic() - mono0, 2),
        final_pose=[round(float(p[0]), 3), round(float(p[1]), 3), round(yaw_of(q), 3)],
        cmds=cmd["n"], cmds_nonzero=cmd["nonzero"], cmds_nonfinite=cmd.get("nonfinite", 0),
        lag={"max_s": round(lag["max_s"], 3), "mean_s": round(lag["sum"] / max(lag["n"], 1), 4),
             "steps_over_50ms": lag["over_50ms"], "steps": lag["n"]},
        traj=traj)
    if scans["published"]:
        result["lidar"] = {"scans": scans["published"], "skipped_busy": scans["skipped_busy"],
                           "cast_ms_mean": round(float(np.mean(scans["cast_ms"])), 1),
                           "cast_ms_max": round(float(np.max(scans["cast_ms"])), 1),
                           "returns_mean": int(np.mean(scans["returns"])),
                           "range_m": args.lidar_range, "tiles_built": field.lidar.tiles_built}
    if route:
        reached = wp_state["reached"]
        result.update(waypoints_reached=sum(1 for r in reached if r not in (None, False)),
                      waypoints=len(route), reached_at_s=reached,
                      closest_m=[round(c, 3) for c in wp_state["closest"]],
                      track_err_mean_m=round(track["sum"] / max(track["n"], 1), 4),
                      track_err_rms_m=round(math.sqrt(track["sq"] / max(track["n"], 1)), 4),
                      track_err_max_m=round(track["max"], 4),
                      resends=wp_state["resends"], route_ack_s=wp_state.get("ack_s"),
                      republished=last_route["republished"],
                      sends_before_ack=wp_state.get("resends_before_ack", 0))
    if layout:
        planned = list(range(layout.corridors))
        last = fstat["last"] or {}
        result["field"] = dict(
            truth.summary(planned), corridors=layout.corridors, row_length_m=layout.length_m,
            row_spacing_m=layout.spacing_m, first_turn=args.first_turn,
            headland_m=layout.headland_m,
            outcome=rows["outcome"] or ("error" if result["error"] else "cut short"),
            node_done=last.get("phase") == "done", node_status=last, phases=fstat["phases"],
            recoveries=fstat["recoveries"], interventions=fstat["interventions"],
            row_entries=fstat["row_entries"],
            node_row_changes_ok=sum(1 for e in fstat["row_entries"]
                                    if e["corridor"] == planned[min(e["row"], len(planned) - 1)]),
            stems_hit=sum(field.hits.values()), stems_hit_by_phase=hits_by_phase,
            stems=int(field.stem_geoms.size), time_s=round(sim_t[0], 2))
        result.update(stems_hit=sum(field.hits.values()), row_outcome=result["field"]["outcome"])
    elif args.rows:
        result.update(row_outcome=rows["outcome"] or ("error" if result["error"] else "cut short"),
                      end_reached=rows["outcome"] == "end reached",
                      progress_m=round(float(p[0]) + 0.6, 2),
                      stems_hit=sum(field.hits.values()), stems_touched=len(field.hits),
                      stems=int(field.stem_geoms.size))
    if bag:
        result["bag"] = args.bag
    return finish(args, result, node, node_proc, log_path)


def finish(args, result, node, node_proc, log_path):
    if node_proc is not None:
        if node_proc.poll() is None:
            result["exit_code"] = stop_node(node_proc)
        else:
            result["exit_code"] = node_proc.returncode
        result["node_log_tail"] = tail(log_path, 6000 if "field" in result else 1500)
        result["node_log"] = log_path
    node.destroy_node()
    rclpy.shutdown()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f)
    short = {k: v for k, v in result.items() if k not in ("traj", "node_log_tail", "route")}
    print(json.dumps(short))
    return 0 if result["error"] is None else 1


if __name__ == "__main__":
    sys.exit(main())
