#!/usr/bin/env bash
# Field-aligned plan vs the built-in rectilinear baseline vs a real slicer
# (PrusaSlicer, Debian package) on the MBB case, all read back from their
# G-code by the same reader and scored by the same `vdpg metrics`.
#
#   scripts/slicer-compare.sh [OUT_DIR [CASE]]
#       (defaults out/slicer-compare and mbb; docs/results.md's table is
#       CASE=mbb-beam)
#
# Installs prusa-slicer with apt-get when it is missing (needs root). A
# comparison for docs/results.md, not a CI test.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/slicer-compare}
CASE=${2:-mbb}
mkdir -p "$OUT"

# The plan's road: d_sep = 0.7 mm wide, d_sep·sin 60° high.
WIDTH=0.7
LAYER=$(python3 -c "import math; print(f'{0.7*math.sin(math.pi/3):.4f}')")

if ! command -v prusa-slicer >/dev/null 2>&1; then
  echo "== installing prusa-slicer (apt-get)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends prusa-slicer
fi
SLICER_VERSION=$(dpkg-query -W -f='${Version}' prusa-slicer 2>/dev/null || echo unknown)

echo "== building vdpg (release)"
cargo build --release --quiet
VDPG=target/release/vdpg

echo "== the MBB solid as STL"
"$VDPG" export-stl --case "$CASE" -o "$OUT/mbb.stl"

echo "== vdpg: field-aligned plan and rectilinear baseline (default printer profile)"
"$VDPG" plan --case "$CASE" -o "$OUT/vdpg.gcode" --baseline-gcode "$OUT/baseline.gcode" \
  --no-metrics --quiet

echo "== PrusaSlicer $SLICER_VERSION: width $WIDTH mm, layers $LAYER mm, 100 % rectilinear, 1 perimeter"
# Same nozzle, filament and bed as the default vdpg profile (generic-175-08);
# every extrusion width 0.7, no skirt, PrusaSlicer's own speeds and
# retraction. The part is centred on the bed (the slicer's default).
prusa-slicer --export-gcode -o "$OUT/slicer.gcode" \
  --nozzle-diameter 0.8 --filament-diameter 1.75 \
  --layer-height "$LAYER" --first-layer-height "$LAYER" \
  --extrusion-width $WIDTH --first-layer-extrusion-width $WIDTH \
  --perimeter-extrusion-width $WIDTH --external-perimeter-extrusion-width $WIDTH \
  --infill-extrusion-width $WIDTH --solid-infill-extrusion-width $WIDTH \
  --top-infill-extrusion-width $WIDTH \
  --fill-density 100% --fill-pattern rectilinear \
  --top-fill-pattern rectilinear --bottom-fill-pattern rectilinear \
  --perimeters 1 --skirts 0 \
  --bed-shape 0x0,300x0,300x300,0x300 --center 150,150 \
  --gcode-flavor marlin2 \
  "$OUT/mbb.stl" 2>&1 | grep -v '\[trace\]' || true
test -s "$OUT/slicer.gcode"

echo "== vdpg metrics on the three G-code files"
# vdpg's files record their bed placement; the slicer's does not: --offset
# fit centres its extrusions on the solid and puts its first layer on the
# solid's bottom face.
"$VDPG" metrics --case "$CASE" --gcode "$OUT/vdpg.gcode" --json >"$OUT/vdpg.json"
"$VDPG" metrics --case "$CASE" --gcode "$OUT/baseline.gcode" --json >"$OUT/baseline.json"
"$VDPG" metrics --case "$CASE" --gcode "$OUT/slicer.gcode" --offset fit --json >"$OUT/slicer.json"

python3 - "$OUT" "$SLICER_VERSION" <<'PY'
import json, sys, re
out, version = sys.argv[1], sys.argv[2]
runs = [("vdpg, field-aligned", "vdpg"), ("vdpg rectilinear baseline", "baseline"),
        (f"PrusaSlicer {version.split('+')[0]}", "slicer")]
m = {k: json.load(open(f"{out}/{k}.json")) for _, k in runs}
layers = {}
for _, k in runs:
    zs = set()
    for line in open(f"{out}/{k}.gcode"):
        if line.startswith(";Z:"):
            zs.add(line[3:].strip())
    layers[k] = len(zs)
rows = [
    ("layers", lambda r, k: str(layers[k])),
    ("extruded paths", lambda r, k: str(r["path_count"])),
    ("road length (mm)", lambda r, k: f'{r["total_length"]:.0f}'),
    ("coverage", lambda r, k: f'{100*r["coverage"]:.2f} %'),
    ("overlap", lambda r, k: f'{100*r["overlap"]:.2f} %'),
    ("over-deposition", lambda r, k: f'{100*r["over_deposition"]:+.2f} %'),
    ("outside the solid (mm³)", lambda r, k: f'{r["outside_solid_volume"]:.0f}'),
    ("minimum spacing (mm)", lambda r, k: f'{r["min_spacing"]:.4f}'),
    ("1st-percentile spacing (mm)", lambda r, k: f'{r["p1_spacing"]:.4f}'),
    ("alignment error (°)", lambda r, k: f'{r["alignment_error_deg"]:.2f}'),
    ("travel (mm, every non-extruding move)", lambda r, k: f'{r["gcode"]["travel_length"]:.0f}'),
    ("travel moves", lambda r, k: str(r["gcode"]["travel_moves"])),
    ("filament (mm)", lambda r, k: f'{r["gcode"]["filament_length"]:.0f}'),
    ("print time (min, acceleration-free)", lambda r, k: f'{r["gcode"]["motion_time_seconds"]/60:.1f}'),
]
print()
print("| MBB | " + " | ".join(n for n, _ in runs) + " |")
print("|---|" + "---:|" * len(runs))
for name, f in rows:
    print(f"| {name} | " + " | ".join(f(m[k], k) for _, k in runs) + " |")
for line in open(f"{out}/slicer.gcode"):
    if "estimated printing time (normal mode)" in line:
        print(f"\nPrusaSlicer's own estimate (with acceleration):{line.split('=')[1].rstrip()}")
PY
