#!/usr/bin/env python3
"""Sysid beyond the library, before and after: the README's table ("Sysid beyond the
library"), printed from the reports it is read from.

Each recording is the project's MuJoCo rover (`mujoco_skid_steer.py --field`) with an effect
outside the candidate library, and the same seed's commands on flat ground with no offset
("without the effect"). Every bag is made afresh in --work, `phantom sysid BAG --bootstrap N
--json` identifies it, and the table says, per recording, what sysid found beyond its flat
recording's chain (effects, `residual_terms` with the report's own words, drift), the 2 s
pose error before → after, the flat recording's, and the ratio of the two after.

  tests/python/sysid_table.py --phantom PHANTOM [--work DIR]

PHANTOM_FIGURE_BUDGET=small (phantom figures --check) makes every recording 40 s and skips
the bootstrap: the same rows, other numbers.
"""
import argparse
import json
import math
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent.parent

# (row label, bag name, seed, duration s, mujoco_skid_steer.py effect arguments, flat bag name)
RECORDINGS = [
    ("5° slope falling toward +y (1)", "slope", 1, 60, ["--slope-deg", "5", "--downhill-deg", "90"], "flat"),
    ("4° slope falling toward 210° (3), held out", "slope210", 3, 60,
     ["--slope-deg", "4", "--downhill-deg", "210"], "flat3"),
    ("6° slope falling toward 320° (5), held out", "slope6", 5, 60,
     ["--slope-deg", "6", "--downhill-deg", "320"], "flat5"),
    ("odometry 0.15 m ahead of the centre (2)", "lever", 2, 60, ["--odom-offset-m", "0.15"], "flat2"),
    ("wheel speeds sagging to 70 % over 120 s (4)", "drift", 4, 120, ["--gain-drift", "0.3"], "flat4"),
]
FLATS = [("flat (1)", "flat", 1, 60), ("flat (2)", "flat2", 2, 60), ("flat (3)", "flat3", 3, 60),
         ("flat (5)", "flat5", 5, 60), ("flat (4), 120 s", "flat4", 4, 120)]


def record(work, name, seed, duration, extra):
    bag = work / f"{name}.mcap"
    if not bag.exists():
        cmd = ([sys.executable, str(HERE / "mujoco_skid_steer.py"), str(bag), str(seed)] + extra
               + ["--field", "--duration", str(duration)])
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=HERE)
    return bag


def identify(phantom, bag, bootstrap, work):
    out = work / f"{bag.stem}.report.json"
    r = subprocess.run([phantom, "sysid", str(bag), "--bootstrap", str(bootstrap), "--json", str(out)],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit(f"sysid_table.py: phantom sysid {bag} failed: {r.stderr.strip()}")
    return json.loads(out.read_text())


def pose(report, which):
    return report[which]["pose_err"]


def discovery_words(report):
    d = report.get("discovery")
    if not d:
        return "no term selected"
    terms = ", ".join(name for name, _ in d.get("selected", []))
    if d.get("kept"):
        return f"discovery kept {terms}"
    return f"discovery's terms not kept ({terms}; ΔBIC {d['delta_ic']:+.1f})"


def effect_words(effect):
    name, p = effect["name"], effect.get("params", {})
    if name == "world_force":
        deg = math.degrees(math.atan2(p["force_y_n"], p["force_x_n"])) % 360
        return f"`world_force` toward {deg:.0f}°"
    if name == "residual_terms":
        terms = ", ".join(f"{k} {v:+.3g}" for k, v in p.items())
        says = effect.get("says")
        return f"`residual_terms` {terms}" + (f" (\"{says}\")" if says else "")
    return f"`{name}`"


def found(report, flat):
    chain = {e["name"] for e in flat["effects"]}
    words = [effect_words(e) for e in report["effects"] if e["name"] not in chain]
    drift = (report.get("windowed") or {}).get("drift") or []
    if drift:
        words.append("drifting: " + ", ".join(d["name"] for d in drift))
    return "; ".join(words) or "nothing beyond its flat recording's chain"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phantom", default=str(REPO / "target/release/phantom"))
    ap.add_argument("--work", type=pathlib.Path, default=pathlib.Path("/tmp/phantom-sysid-table"))
    args = ap.parse_args()
    small = os.environ.get("PHANTOM_FIGURE_BUDGET") == "small"
    work = args.work.resolve() / ("small" if small else "full")
    work.mkdir(parents=True, exist_ok=True)
    bootstrap = 0 if small else 20
    dur = (lambda d: 40) if small else (lambda d: d)

    reports = {}
    for _, name, seed, duration in FLATS:
        reports[name] = identify(args.phantom, record(work, name, seed, dur(duration), []), bootstrap, work)
    print("| recording (`--field`, seed) | found beyond its flat recording | pose error at 2 s, "
          "before → after | without the effect | ratio |")
    print("|---|---|---|---|---|")
    for label, name, seed, duration, extra, flat_name in RECORDINGS:
        r = identify(args.phantom, record(work, name, seed, dur(duration), extra), bootstrap, work)
        f = reports[flat_name]
        print(f"| {label} | {found(r, f)}; {discovery_words(r)} | {pose(r, 'error_before'):.3f} → "
              f"{pose(r, 'error_after'):.4f} m | {pose(f, 'error_before'):.3f} → "
              f"{pose(f, 'error_after'):.4f} m | {pose(r, 'error_after') / pose(f, 'error_after'):.2f}× |")
    grass = identify(args.phantom, REPO / "bags/sysid_grass.mcap", bootstrap, work) if not small else None
    if grass is not None:
        print(f"| `bags/sysid_grass.mcap` | {discovery_words(grass)} | {pose(grass, 'error_before'):.3f} → "
              f"{pose(grass, 'error_after'):.4f} m | | |")
    else:
        print("| `bags/sysid_grass.mcap` | (skipped at the small budget) | | | |")
    for label, name, _, _ in FLATS:
        r = reports[name]
        print(f"| {label} | {discovery_words(r)} | {pose(r, 'error_before'):.3f} → "
              f"{pose(r, 'error_after'):.4f} m | | |")


if __name__ == "__main__":
    main()
