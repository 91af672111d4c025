#!/usr/bin/env python3
"""Layers of the G-code vdpg writes, per part: layer count, layer heights,
coverage, over-deposition, material against the part's volume, and the
minimum spacing in the plan and in the G-code (issue 14's figures).

    scripts/layers-compare.py [--vdpg target/release/vdpg] [--work DIR] [CASE...]

Fields are made once in DIR (default /tmp/vdpg-layers) with `vdpg optimize`
/ `vdpg convert`; a noisy copy of the MBB adds Gaussian z-components of
sigma 0.02 to its orientations (seed 1). One markdown table on stdout.
"""
import argparse, json, math, os, random, subprocess, sys

CASES = {
    # name: (how to make the field, plan input flags)
    "mbb": (None, ["--case", "mbb"]),
    "mbb-beam": (None, ["--case", "mbb-beam"]),
    "mbb-thick": (None, ["--case", "mbb-thick"]),
    "mbb-plate": (None, ["--case", "mbb-plate"]),
    "mbb-nelz2": (["optimize", "--case", "mbb", "--nelz", "2"], None),
    "plate-240x32x1": (["optimize", "--case", "mbb", "--nelx", "240", "--nely", "32",
                        "--nelz", "1", "--element-size", "1"], None),
    "cantilever-240x120x4": (["optimize", "--case", "cantilever", "--nelx", "240",
                              "--nely", "120", "--nelz", "4", "--element-size", "1"], None),
    "mbb-noisy": ("noisy", None),
}


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def field_flags(vdpg, work, name):
    make, flags = CASES[name]
    if flags is not None:
        return flags
    path = os.path.join(work, name + ".json")
    if not os.path.exists(path):
        if make == "noisy":
            base = os.path.join(work, "mbb-base.json")
            run([vdpg, "convert", "--case", "mbb", "-o", base])
            f = json.load(open(base))
            rng = random.Random(1)
            out = []
            for v in f["orientations"]:
                v = [v[0], v[1], v[2] + rng.gauss(0.0, 0.02)]
                n = math.sqrt(sum(c * c for c in v))
                out.append([c / n for c in v])
            f["orientations"] = out
            json.dump(f, open(path, "w"))
        else:
            run([vdpg] + make + ["-o", path])
    return ["--field", path]


def gcode_layers(path):
    zs, heights = [], set()
    for line in open(path):
        if line.startswith(";Z:"):
            zs.append(float(line[3:]))
        elif line.startswith(";HEIGHT:"):
            heights.add(float(line[8:]))
    steps = [round(b - a, 3) for a, b in zip(zs, zs[1:])]
    return zs, sorted(set(steps)), sorted(heights)


def measure(vdpg, work, name):
    flags = field_flags(vdpg, work, name)
    gcode = os.path.join(work, name + ".gcode")
    summary = os.path.join(work, name + ".summary.json")
    if os.path.exists(gcode):
        os.remove(gcode)
    p = subprocess.run([vdpg, "plan"] + flags + ["-o", gcode, "--summary", summary, "-q"],
                       capture_output=True, text=True)
    s = json.load(open(summary))
    m = s["metrics"]
    row = {"case": name, "paths": m["path_count"], "coverage": m["coverage"],
           "over_deposition": m["over_deposition"], "min_spacing_plan": m["min_spacing"],
           "layout": s.get("layout")}
    if p.returncode != 0:
        row["refused"] = p.stderr.strip().splitlines()[-1]
        return row
    zs, steps, heights = gcode_layers(gcode)
    g = json.loads(run([vdpg, "metrics"] + flags + ["--gcode", gcode, "--json"]).stdout)
    filament = s["gcode"]["filament_volume"]
    row.update(layers=len(zs), z_steps=steps, heights=heights,
               material=filament / m["solid_volume"] - 1.0,
               min_spacing_gcode=g["min_spacing"])
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vdpg", default="target/release/vdpg")
    ap.add_argument("--work", default="/tmp/vdpg-layers")
    ap.add_argument("cases", nargs="*", default=list(CASES))
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    vdpg = os.path.abspath(a.vdpg)
    print("| part | paths | layers | layer steps in the G-code (mm) | ;HEIGHT | coverage | "
          "over-dep. (tubes) | material vs part | min spacing plan / G-code |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in a.cases:
        try:
            r = measure(vdpg, a.work, name)
        except subprocess.CalledProcessError as e:
            print(f"| {name} | failed: {e.stderr.strip().splitlines()[-1:]} |")
            continue
        if "refused" in r:
            print(f"| {name} | {r['paths']} | no G-code: {r['refused']} | | | {r['coverage']*100:.2f} % "
                  f"| {r['over_deposition']*100:+.2f} % | | {r['min_spacing_plan']:.4f} / - |")
            continue
        steps = ", ".join(f"{x:.3f}" for x in r["z_steps"][:6]) + (" …" if len(r["z_steps"]) > 6 else "")
        hs = ", ".join(f"{x:.3f}" for x in r["heights"])
        print(f"| {name} | {r['paths']} | {r['layers']} | {steps} | {hs} | {r['coverage']*100:.2f} % "
              f"| {r['over_deposition']*100:+.2f} % | {r['material']*100:+.2f} % "
              f"| {r['min_spacing_plan']:.4f} / {r['min_spacing_gcode']:.4f} |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
