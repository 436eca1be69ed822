#!/usr/bin/env python3
"""Closed-loop transfer benchmark in the independent MuJoCo field (`mujoco_field.py`), driving
the installed nodes over rclpy in real time. Prints a markdown table (and --json).

Scenarios, each on every --terrain, --runs times (run r uses the same seeded route or row for
every controller, so the controllers are compared on the same ground):
  waypoints  8 waypoints 1.5-3 m apart, turns within ±π/2, 0.3 m tolerance
  critical   the thesis' critical configuration: 8 waypoints 0.5-1 m apart, turns within
             ±2 rad, 0.1 m tolerance (nmpc_expert with its `tight_tolerance` configuration,
             the waypoint node with -p tolerance_m:=0.1)
  rows       a 12 m crop row, `under_canopy` bare: end reached, stems hit
  field      a whole field of 3 corridors of 12 m (--field-rows, --field-row-m,
             --row-spacing), the `field` node bare with -p field.rows:=3 -p
             row_change.row_spacing_m:=S (as `ros2 run phantom field`): rows driven end to end
             (the simulator's ground truth), row changes into the right corridor, the node's
             own interventions and recoveries with their reasons, stems hit, time
Controllers on the waypoint scenarios: `nmpc` (nmpc_expert as shipped), `nmpc_cal` (the same
with -p model_from_twin:=true -p twin_params:=<twin>, where <twin> is what `phantom sysid`
identified from a 60 s open-loop bag of this simulator on that terrain:
`mujoco_skid_steer.py --field`), and the `waypoint` node with each --model-dir (default the
bundled `waypoint` LPC and `waypoint_vq` VQ-LPC; a path works, e.g. a retrained model).

  tests/python/transfer_bench.py --prefix PREFIX [--runs N] [--json OUT]

PREFIX is an install of deploy/install.sh. Each run gets its own ROS_DOMAIN_ID (--domain
base). A node that dies, never advertises or never publishes is reported with its reason.

Under PHANTOM_FIGURE_BUDGET=small (`phantom figures --check`: a README table's shape, not its
numbers) every cell is one run and the calibration bags 20 s, whatever --runs and --calib-s say.
"""
import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
TERRAINS = ["grass", "asphalt", "granular"]
SCENARIOS = {
    "waypoints": {"waypoints": 8, "spacing": [1.5, 3.0], "max_turn": math.pi / 2,
                  "tolerance": 0.3},
    "critical": {"waypoints": 8, "spacing": [0.5, 1.0], "max_turn": 2.0, "tolerance": 0.1},
}
ROW_M = 12.0
ALL_SCENARIOS = ["waypoints", "critical", "rows", "field"]


def controllers(args, twin):
    """(name, node, ROS args) per controller for a waypoint scenario."""
    out = [("nmpc", "nmpc_expert", [])]
    if twin:
        out.append(("nmpc_cal", "nmpc_expert",
                    ["-p", "model_from_twin:=true", "-p", f"twin_params:={twin}"]))
    for md in args.model_dir:
        out.append((pathlib.Path(md).name if os.sep in md else md, "waypoint",
                    ["-p", f"model_dir:={md}"]))
    return out


def slope_args(args):
    """The simulator's slope options (the calibration bag and every episode share them)."""
    if not args.slope_deg:
        return []
    return ["--slope-deg", str(args.slope_deg), "--downhill-deg", str(args.downhill_deg)]


def calibrate(args, terrain, work):
    """A 60 s open-loop bag of this simulator on `terrain`, then `phantom sysid` on it: the
    twin file (and the report's headline numbers)."""
    bag, twin, report = (work / f"sysid_{terrain}.mcap", work / f"twin_{terrain}.yaml",
                         work / f"sysid_{terrain}.json")
    subprocess.run([sys.executable, str(HERE / "mujoco_skid_steer.py"), str(bag),
                    str(args.seed), "--field", "--terrain", terrain,
                    "--duration", str(args.calib_s)] + slope_args(args),
                   check=True, stdout=subprocess.DEVNULL)
    r = subprocess.run([str(args.prefix / "lib/phantom/phantom"), "sysid", str(bag), "--out",
                        str(twin), "--json", str(report)], capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"phantom sysid on {bag} failed:\n{r.stderr}")
    rep = json.loads(report.read_text())
    effects = {e["name"]: e.get("params", {}) for e in rep.get("effects", [])}
    return twin, {"effects": effects,
                  "pose_err_before_m": rep.get("error_before", {}).get("pose_err"),
                  "pose_err_after_m": rep.get("error_after", {}).get("pose_err")}


def episode(args, work, tag, node, node_args, field_args):
    """One run of mujoco_field.py around `node`; its JSON outcome."""
    out = work / f"{tag}.json"
    cmd = ([sys.executable, str(HERE / "mujoco_field.py")] + field_args + slope_args(args)
           + ["--node", str(args.prefix / "lib/phantom" / node), "--json", str(out), "--"]
           + node_args)
    t = time.monotonic()
    for _attempt in range(3):  # another domain if this one is in use
        args.domain_next += 1
        env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain + args.domain_next % 30),
                   AMENT_PREFIX_PATH=str(args.prefix), RMW_IMPLEMENTATION="rmw_fastrtps_cpp")
        out.unlink(missing_ok=True)
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if not out.exists():
            return {"error": f"mujoco_field.py exited {r.returncode}: {r.stderr[-1500:]}"}
        res = json.loads(out.read_text())
        if not (res.get("error") or "").startswith("domain busy"):
            break
    res["bench_wall_s"] = round(time.monotonic() - t, 1)
    if "field" in res:
        f = res["field"]
        what = (f"{f['outcome']}: {f['rows_end_to_end']}/{f['corridors']} rows end to end, "
                f"{len(f['interventions'])} interventions "
                f"{[i.get('reason') for i in f['interventions']]}, {f['stems_hit']} stems hit, "
                f"{f['time_s']} s")
    elif "waypoints" in res:
        what = f"{res['waypoints_reached']}/{res['waypoints']} reached"
    else:
        what = f"{res.get('row_outcome')}, {res.get('stems_hit')} stems hit"
    print(f"  {tag}: " + (res["error"] or what) + f" ({res['bench_wall_s']} s)",
          file=sys.stderr, flush=True)
    return res


def field_table(args, table):
    """The field scenario's markdown table: per terrain, the runs' sums."""
    lines = [f"| field ({args.field_rows} x {args.field_row_m:g} m, {args.row_spacing:g} m "
             f"apart{', no leaves' if args.no_leaves else ''}) | terrain | runs done (node) | rows end to end | row changes ok | "
             "interventions (reasons) | recoveries (reasons) | stems hit (row / row change) | "
             "time, s | sim lag mean / max, s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for terrain in args.terrain:
        rs = [r for r in table.get(("field", terrain), {}).get("field", []) if "field" in r]
        fs = [r["field"] for r in rs]
        n = len(fs)

        def reasons(key):
            out = {}
            for f in fs:
                for e in f[key]:
                    why = e.get("reason") or "?"
                    out[why] = out.get(why, 0) + 1
            return (f"{sum(out.values())}" + (" (" + "; ".join(
                f"{k}{f' ×{v}' if v > 1 else ''}" for k, v in out.items()) + ")" if out else ""))
        hits_row = sum(f["stems_hit_by_phase"].get("row", 0) for f in fs)
        hits_turn = sum(f["stems_hit_by_phase"].get("row_change", 0) for f in fs)
        lag_mean = max((r["lag"]["mean_s"] for r in rs), default=0)
        lag_max = max((r["lag"]["max_s"] for r in rs), default=0)
        times = ", ".join(f"{f['time_s']:.0f}" for f in fs)
        lines.append(
            f"| field | {terrain} | {sum(f['node_done'] for f in fs)}/{n} | "
            f"{sum(f['rows_end_to_end'] for f in fs)}/{sum(f['corridors'] for f in fs)} | "
            f"{sum(f['row_changes_ok'] for f in fs)}/{sum(f['corridors'] - 1 for f in fs)} | "
            f"{reasons('interventions')} | {reasons('recoveries')} | "
            f"{sum(f['stems_hit'] for f in fs)} ({hits_row} / {hits_turn}) | "
            f"{times} | "
            f"{lag_mean:.3f} / {lag_max:.2f} |")
    return lines


def cell(results, key):
    ok = [r for r in results if not r.get("error")]
    errs = len(results) - len(ok)
    if key == "waypoints":
        s = f"{sum(r['waypoints_reached'] for r in ok)}/{sum(r['waypoints'] for r in ok)}"
        errs_m = [r["track_err_rms_m"] for r in ok if "track_err_rms_m" in r]
        if errs_m:
            s += f", {sum(errs_m) / len(errs_m):.3f} m"
    else:
        s = f"{sum(r['end_reached'] for r in ok)}/{len(ok)} ends, {sum(r['stems_hit'] for r in ok)} hits"
    return s + (f" ({errs} failed)" if errs else "")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", type=pathlib.Path, required=True)
    ap.add_argument("--terrain", nargs="+", default=TERRAINS, choices=TERRAINS)
    ap.add_argument("--scenario", nargs="+", default=["waypoints", "critical", "rows"],
                    choices=ALL_SCENARIOS)
    ap.add_argument("--field-rows", type=int, default=3, help="field: corridors to drive")
    ap.add_argument("--field-row-m", type=float, default=ROW_M, help="field: row length, m")
    ap.add_argument("--row-spacing", type=float, default=0.76,
                    help="field and rows: row spacing, m (the field's, and the field node's)")
    ap.add_argument("--first-turn", choices=["left", "right"], default="left")
    ap.add_argument("--no-leaves", action="store_true",
                    help="field and rows: crop rows without leaf clutter")
    ap.add_argument("--spawn-yaw", type=float, default=0.0,
                    help="rows: start turned this far off the rows, rad (left, then right)")
    ap.add_argument("--model-dir", nargs="+", default=["waypoint", "waypoint_vq"],
                    help="waypoint-node models (a folder under share/phantom/models, or a path)")
    ap.add_argument("--canopy-model-dir", help="under_canopy model (default: bare, its own)")
    ap.add_argument("--row-change-model-dir",
                    help="field: the field node's row-change model (default: bare, its own)")
    ap.add_argument("--no-calibrated", action="store_true", help="skip nmpc_cal (no sysid)")
    ap.add_argument("--slope-deg", type=float, default=0.0,
                    help="every world (calibration bag and episodes) on a side slope of this "
                         "many degrees (mujoco_skid_steer.py / mujoco_field.py --slope-deg)")
    ap.add_argument("--downhill-deg", type=float, default=90.0,
                    help="world direction the slope falls toward (0 = +x, 90 = +y)")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--calib-s", type=float, default=60.0)
    ap.add_argument("--domain", type=int, default=200,
                    help="ROS_DOMAIN_IDs used: DOMAIN..DOMAIN+29 (default 200)")
    ap.add_argument("--work", type=pathlib.Path, default=pathlib.Path("/tmp/phantom-transfer-bench"))
    ap.add_argument("--json", type=pathlib.Path)
    args = ap.parse_args()
    # Each run takes a domain in [--domain, --domain + 29]; Fast DDS refuses domains over 232
    # (its ports overflow), and every run would fail with no message of its own.
    if not 0 <= args.domain <= 232 - 29:
        ap.error(f"--domain {args.domain}: runs use domains up to --domain + 29, and ROS 2 "
                 "domains end at 232; take --domain 0..203")
    if os.environ.get("PHANTOM_FIGURE_BUDGET") == "small":
        args.runs, args.calib_s = 1, min(args.calib_s, 20.0)
    args.prefix = args.prefix.resolve()
    args.domain_next = 0
    args.work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    report = {"runs": args.runs, "seed": args.seed, "calibration": {}, "episodes": []}
    table = {}  # (scenario, terrain) -> {controller: [results]}
    for ti, terrain in enumerate(args.terrain):
        twin = None
        if not args.no_calibrated and any(s in SCENARIOS for s in args.scenario):
            twin, cal = calibrate(args, terrain, args.work)
            report["calibration"][terrain] = dict(cal, twin=str(twin))
            print(f"{terrain}: sysid {cal}", file=sys.stderr, flush=True)
        for scen in args.scenario:
            for run in range(args.runs):
                seed = args.seed + 1000 * run + 10 * ti + ALL_SCENARIOS.index(scen)
                if scen == "field":
                    node_args = ["-p", f"field.rows:={args.field_rows}",
                                 "-p", f"field.first_turn:={args.first_turn}",
                                 "-p", f"row_change.row_spacing_m:={args.row_spacing}"]
                    if args.row_change_model_dir:
                        node_args += ["-p", f"row_change_model_dir:={args.row_change_model_dir}"]
                    plan = [("field", "field", node_args)]
                    field = ["--terrain", terrain, "--seed", str(seed),
                             "--rows", str(args.field_row_m), "--corridors", str(args.field_rows),
                             "--row-spacing", str(args.row_spacing),
                             "--first-turn", args.first_turn]
                    field += ["--no-leaves"] if args.no_leaves else []
                elif scen == "rows":
                    node_args = ([] if not args.canopy_model_dir
                                 else ["-p", f"model_dir:={args.canopy_model_dir}"])
                    plan = [("under_canopy", "under_canopy", node_args)]
                    # Turned off the rows by ±--spawn-yaw, left on even runs, right on odd.
                    yaw = args.spawn_yaw * (1 if run % 2 == 0 else -1)
                    field = (["--terrain", terrain, "--seed", str(seed), "--rows", str(ROW_M),
                              "--row-spacing", str(args.row_spacing), "--spawn-yaw", str(yaw)]
                             + (["--no-leaves"] if args.no_leaves else []))
                else:
                    sc = SCENARIOS[scen]
                    plan = controllers(args, twin)
                    field = ["--terrain", terrain, "--seed", str(seed),
                             "--waypoints", str(sc["waypoints"]),
                             "--spacing", *map(str, sc["spacing"]),
                             "--max-turn", str(sc["max_turn"]),
                             "--tolerance", str(sc["tolerance"])]
                for name, node, node_args in plan:
                    extra = []
                    if scen == "critical":
                        extra = (["-p", "config:=tight_tolerance"] if node == "nmpc_expert"
                                 else ["-p", f"tolerance_m:={SCENARIOS[scen]['tolerance']}"])
                    tag = f"{scen}_{terrain}_{name}_{run}"
                    res = episode(args, args.work, tag, node, node_args + extra, field)
                    res.pop("traj", None)
                    res.update(scenario=scen, controller=name, run=run)
                    report["episodes"].append(res)
                    table.setdefault((scen, terrain), {}).setdefault(name, []).append(res)
                    if args.json:  # as it goes: an interrupted bench keeps what it measured
                        args.json.write_text(json.dumps(report, indent=1))
    report["wall_s"] = round(time.monotonic() - t0, 1)
    lines = []
    wp_scens = [s for s in args.scenario if s in SCENARIOS]
    if wp_scens:
        names = [n for n, _, _ in controllers(args, None if args.no_calibrated else "x")]
        lines.append("waypoints reached, cross-track RMS from the legs (mean of the runs)"
                     + (f"; ground tilted {args.slope_deg:g}° falling toward {args.downhill_deg:g}°"
                        if args.slope_deg else ""))
        lines.append("")
        lines.append("| scenario | terrain | " + " | ".join(names) + " |")
        lines.append("|---|---|" + "---|" * len(names))
        for scen in wp_scens:
            for terrain in args.terrain:
                row = table.get((scen, terrain), {})
                lines.append(f"| {scen} | {terrain} | "
                             + " | ".join(cell(row.get(n, []), "waypoints") for n in names)
                             + " |")
    if "rows" in args.scenario:
        lines.append("")
        lines.append(f"| under-canopy, {ROW_M:g} m rows {args.row_spacing:g} m apart"
                     f"{', no leaves' if args.no_leaves else ''}"
                     f"{f', spawned ±{args.spawn_yaw:g} rad' if args.spawn_yaw else ''} | "
                     "terrain | rows to the end | stems hit |")
        lines.append("|---|---|---|---|")
        for terrain in args.terrain:
            rs = [r for r in table.get(("rows", terrain), {}).get("under_canopy", [])
                  if not r.get("error")]
            lines.append(f"| {args.canopy_model_dir or 'under_canopy'} | {terrain} | {sum(r['end_reached'] for r in rs)}/"
                         f"{len(rs)} | {sum(r['stems_hit'] for r in rs)} |")
    if "field" in args.scenario:
        lines.append("")
        lines.extend(field_table(args, table))
    failures = [r for r in report["episodes"] if r.get("error")]
    for r in failures:
        lines.append(f"\n- {r['scenario']} {r.get('terrain')} {r['controller']} run {r['run']}: "
                     f"{r['error']}; node log: {r.get('node_log_tail', '')[-400:]!r}")
    lags = [r["lag"]["max_s"] for r in report["episodes"] if "lag" in r]
    casts = [r["lidar"]["cast_ms_mean"] for r in report["episodes"] if "lidar" in r]
    lines.append("")
    lines.append(f"{len(report['episodes'])} episodes, {args.runs} run(s) per cell, "
                 f"{report['wall_s']:.0f} s; sim behind the wall clock by at most "
                 f"{max(lags, default=0):.2f} s; lidar cast {min(casts, default=0):.0f}-"
                 f"{max(casts, default=0):.0f} ms a scan (episode means)")
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
