#!/usr/bin/env python3
"""Continuity of vdpg's roads per built-in planar case (issue 15's figures):
path starts per metre of road, median path length, share of the road in
paths shorter than 5 mm and 20 mm, retractions, travel, print time
(acceleration-free), coverage, over-deposition, volume outside the solid.

    scripts/continuity.py [--vdpg target/release/vdpg] [--work DIR] [CASE...]

One markdown table on stdout; `vdpg plan --case C --paths --summary -o` per case.
"""
import argparse, json, math, os, statistics, subprocess

CASES = ["mbb", "mbb-beam", "mbb-thick", "mbb-plate"]


def row(vdpg, work, case):
    paths_file = os.path.join(work, case + ".paths.json")
    summary = os.path.join(work, case + ".summary.json")
    gcode = os.path.join(work, case + ".gcode")
    subprocess.run([vdpg, "plan", "--case", case, "--paths", paths_file, "--summary", summary,
                    "-o", gcode, "-q"], check=True, capture_output=True)
    paths = json.load(open(paths_file))["paths"]
    lengths = [sum(math.dist(a, b) for a, b in zip(p, p[1:])) for p in paths]
    total = sum(lengths)
    s = json.load(open(summary))
    m, g = s["metrics"], s["gcode"]
    share = lambda cap: sum(l for l in lengths if l < cap) / total
    return (f"| {case} | {len(paths)} | {len(paths) / (total / 1000):.1f} | "
            f"{statistics.median(lengths):.1f} | {share(5) * 100:.1f} % | {share(20) * 100:.1f} % | "
            f"{g['retractions']} | {g['travel']['length']:.0f} | {g['print_time_seconds'] / 60:.0f} | "
            f"{m['coverage'] * 100:.2f} % | {m['over_deposition'] * 100:+.2f} % | "
            f"{m['outside_solid_volume'] / m['solid_volume'] * 100:.1f} % |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vdpg", default="target/release/vdpg")
    ap.add_argument("--work", default="/tmp/vdpg-continuity")
    ap.add_argument("cases", nargs="*", default=CASES)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    print("| case | paths | starts / m | median length (mm) | road in paths < 5 mm | < 20 mm | "
          "retractions | travel (mm) | print time (min) | coverage | over-dep. | outside solid |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for c in a.cases:
        print(row(os.path.abspath(a.vdpg), a.work, c), flush=True)


if __name__ == "__main__":
    main()
