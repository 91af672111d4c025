#!/usr/bin/env python3
"""vdpg's field-aligned plan (inside the voxel and the smooth solid), vdpg's
rectilinear baseline and PrusaSlicer, side by side on every planar case
(issue 15), all four read back from their G-code the same way.

    scripts/slicer-compare.py [--vdpg target/release/vdpg] [--work DIR]
                              [--printer config/printers/generic-175-08.toml]
                              [--prusa-slicer prusa-slicer] [--slicer-speeds profile|own]
                              [--limit KEY=VALUE ...] [CASE ...]

CASE is a built-in plan case (`vdpg cases`), a load case of `vdpg optimize`
(cantilever, lbracket: the field is optimised into WORK/CASE/CASE.vti
first) or a field file. Default: mbb mbb-beam mbb-thick mbb-plate
cantilever lbracket. A case whose plan is not a layered planar plan is
left out (said so on stdout).

Per case, in WORK/CASE/:

* `vdpg export-stl` → solid.stl; `vdpg plan --summary --baseline-gcode`
  → vdpg.gcode (field-aligned), baseline.gcode (rectilinear ±45°);
  `vdpg plan --set plan.solid="smooth"` → vdpg-smooth.gcode (inside the
  smooth solid, docs/continuity.md);
* PrusaSlicer on solid.stl with the plan's road: every extrusion width
  d_sep (the summary's), layer and first-layer height the plan's own
  (summary layout, checked against the G-code's `;HEIGHT:`), 100 %
  rectilinear, 1 perimeter, no skirt; nozzle, filament, bed, temperatures
  and (with `--slicer-speeds profile`, the default) speeds, Z speed,
  volumetric limit and retraction from the printer profile → slicer.gcode;
* `vdpg metrics --gcode F --json` (`--offset fit` for the slicer's file) →
  NAME.metrics.json, the figures against the voxel solid (the STL's) and
  against the smooth solid; this script's own reading of the same file (path
  lengths, retractions, layers, an acceleration-aware time) →
  NAME.gcode.json, after checking that it finds the same paths, road
  length, travel, filament and acceleration-free time as vdpg's reader;
* figures.json: every figure in the tables. WORK/figures.json: all cases.

One markdown table per case on stdout, the command line at the top.

Print time, acceleration-aware (`accel_time`, the same for all three
files): every G0/G1 move is a block with a trapezoidal velocity profile;
its acceleration is the move kind's (extruding, travel, or E-only
retract/unretract) capped by each axis' maximum acceleration over the
axis' share of the move, its cruise speed the feed capped by each axis'
maximum feed rate likewise. Junction speeds follow Marlin 2's classic jerk
planner (CLASSIC_JERK, planner.cpp), over the axes X Y Z E: at most the
smaller cruise speed, scaled down until each axis' velocity change (the
difference when the axis keeps its direction, the larger speed when it
reverses) is within its jerk; where both moves' safe speeds (the fastest
start from rest with every axis within its jerk) exceed that, the later
move's safe speed. Forward and backward passes make every block's entry and
exit speeds reachable within its length. Motion starts from rest at the
start of the file and after G28, G4 (its dwell is added), M400, M109 and
M190, and ends at rest before them and at the end. Homing takes no time
here (PrusaSlicer's own estimate times a G28 as a move to 0 at the modal
feed: its end template's `G28 X0` is most of the difference between the
two estimates on its file). Any M201/M203/M204/M205 in a file is ignored:
the limits are LIMITS (PrusaSlicer 2.5's machine-limit defaults, normal
mode; the printer profile has no acceleration values), or `--limit
KEY=VALUE`, and the same values are given to PrusaSlicer, so its own
estimate uses them too.
"""
import argparse
import datetime
import json
import math
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import tomllib

CASES = ["mbb", "mbb-beam", "mbb-thick", "mbb-plate", "cantilever", "lbracket"]
# `vdpg optimize --case` load cases that are not built-in plan cases.
OPTIMISE = {"cantilever", "lbracket", "3d"}
GENERATORS = [("vdpg", "vdpg, field-aligned"), ("vdpg-smooth", "vdpg, smooth solid"),
              ("baseline", "vdpg rectilinear baseline"), ("slicer", "PrusaSlicer")]
# `vdpg plan --set` of the generators planned by vdpg beside the default.
VARIANTS = {"vdpg-smooth": ['plan.solid="smooth"']}

# Machine limits of the acceleration-aware time (mm/s², mm/s): PrusaSlicer
# 2.5's defaults (normal mode). Axis order X Y Z E.
LIMITS = {
    "accel_extruding": 1500.0, "accel_travel": 1500.0, "accel_retracting": 1500.0,
    "max_accel_x": 9000.0, "max_accel_y": 9000.0, "max_accel_z": 500.0, "max_accel_e": 10000.0,
    "max_feed_x": 500.0, "max_feed_y": 500.0, "max_feed_z": 12.0, "max_feed_e": 120.0,
    "jerk_x": 10.0, "jerk_y": 10.0, "jerk_z": 0.2, "jerk_e": 2.5,
}
AXES = "xyze"
STOP_COMMANDS = {("G", 28), ("G", 4), ("M", 400), ("M", 109), ("M", 190)}


class Failure(Exception):
    """A step failed; the message says which and why."""


def run(cmd, log=None):
    """Runs `cmd`; on failure raises Failure with its stderr."""
    r = subprocess.run(cmd, capture_output=True, text=True)
    if log:
        with open(log, "w") as f:
            f.write(r.stdout + r.stderr)
    if r.returncode != 0:
        raise Failure(f"{shlex.join(cmd)} exited with {r.returncode}:\n{r.stderr.strip()[-2000:]}")
    return r.stdout


# ---------------------------------------------------------------- G-code


WORD = re.compile(r"([A-Za-z])[ \t]*([0-9.+-]*)")
NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)$")


def strip(raw):
    """`;` and `( … )` comments and a trailing `*checksum` removed."""
    out, paren = [], False
    for ch in raw:
        if paren:
            paren = ch != ")"
            continue
        if ch == ";":
            break
        if ch == "(":
            paren = True
            continue
        out.append(ch)
    s = "".join(out)
    star = s.rfind("*")
    if star >= 0 and s[star + 1:].strip().isdigit():
        s = s[:star]
    return s


def words(line):
    out = []
    for m in WORD.finditer(line):
        num = m.group(2)
        out.append((m.group(1).upper(), float(num) if NUMBER.match(num) else None))
    return out


def read_gcode(path):
    """Reads a G-code file as vdpg's reader does (src/print/gcode.rs):
    extruded runs (a run of moves that change X Y Z and increase E; any
    other X/Y/Z move ends it) and the same counts, plus what vdpg's reader
    does not give: the path lengths, retractions (runs of E-decreasing
    moves, or G10), extruding layers, and the move list for `accel_time`.
    """
    pos, off = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    e, unit, rel_xyz, rel_e, feed = 0.0, 1.0, False, False, 0.0
    paths, open_len, open_pts = [], 0.0, 0
    st = dict(travel_moves=0, extrusion_moves=0, filament_length=0.0, travel_length=0.0,
              motion_time_seconds=0.0, untimed_moves=0, retractions=0)
    retracted = False
    layer_z = set()
    moves = []  # (dx, dy, dz, de, feed mm/s) or ("stop", dwell seconds)

    def close():
        nonlocal open_len, open_pts
        if open_pts >= 2:
            paths.append(open_len)
        open_len, open_pts = 0.0, 0

    with open(path, errors="replace") as f:
        for raw in f:
            ws = words(strip(raw))
            cmds = [(l, v) for l, v in ws if l in "GMT"]
            if not cmds:
                continue
            first = cmds[0]
            code = int(first[1]) if first[1] is not None and first[1] == int(first[1]) else None
            letter = first[0]
            if (letter, code) in STOP_COMMANDS:
                dwell = 0.0
                if (letter, code) == ("G", 4):
                    for l, v in ws:
                        if l == "P" and v is not None:
                            dwell = v / 1000.0
                        elif l == "S" and v is not None:
                            dwell = v
                moves.append(("stop", dwell))
            if (letter, code) in (("G", 10), ("G", 11)):
                # Firmware retraction (vdpg's reader ignores it: no E).
                if code == 10 and not retracted:
                    st["retractions"] += 1
                retracted = code == 10
            handled = (letter == "G" and code in (0, 1, 2, 3, 20, 21, 28, 90, 91, 92)) or \
                      (letter == "M" and code in (82, 83))
            if not handled:
                continue
            params = [(l, v) for l, v in ws if l not in "GMTN"]
            for l, v in cmds:
                if v is None or v != int(v):
                    if l == letter and v is None:
                        raise Failure(f"{path}: bad number in {raw.strip()!r}")
                    continue
                c = int(v)
                if l == "G" and c in (0, 1):
                    target, de, names_xyz = list(pos), 0.0, False
                    for pl, pv in params:
                        if pv is None:
                            raise Failure(f"{path}: bad number in {raw.strip()!r}")
                        pv *= unit
                        if pl in "XYZ":
                            a = "XYZ".index(pl)
                            names_xyz = True
                            target[a] = target[a] + pv if rel_xyz else pv + off[a]
                        elif pl == "E":
                            new = e + pv if rel_e else pv
                            de += new - e
                            e = new
                        elif pl == "F" and pv > 0:
                            feed = pv
                    moved = target != pos
                    d = [t - p for t, p in zip(target, pos)]
                    dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) if moved else abs(de)
                    if dist > 0:
                        if feed > 0:
                            st["motion_time_seconds"] += dist / (feed / 60.0)
                            moves.append((d[0], d[1], d[2], de, feed / 60.0))
                        else:
                            st["untimed_moves"] += 1
                    if de < 0:
                        if not retracted:
                            st["retractions"] += 1
                        retracted = True
                    elif de > 0:
                        retracted = False
                    if moved and de > 0:
                        open_pts = open_pts + 2 if open_pts == 0 else open_pts + 1
                        open_len += math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                        st["extrusion_moves"] += 1
                        st["filament_length"] += de
                        layer_z.add(round(target[2], 4))
                    elif names_xyz and de <= 0:
                        close()
                        st["travel_moves"] += 1
                        st["travel_length"] += math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                    pos = target
                elif l == "G" and c in (2, 3):
                    raise Failure(f"{path}: arcs (G2/G3) are not supported: {raw.strip()!r}")
                elif l == "G" and c == 20:
                    unit = 25.4
                elif l == "G" and c == 21:
                    unit = 1.0
                elif l == "G" and c == 28:
                    axes = [("XYZ".index(pl)) for pl, _ in params if pl in "XYZ"] or [0, 1, 2]
                    close()
                    for a in axes:
                        pos[a] = 0.0
                        off[a] = 0.0
                elif l == "G" and c == 90:
                    rel_xyz, rel_e = False, False
                elif l == "G" and c == 91:
                    rel_xyz, rel_e = True, True
                elif l == "G" and c == 92:
                    named = False
                    for pl, pv in params:
                        if pv is None:
                            continue
                        pv *= unit
                        if pl in "XYZ":
                            a = "XYZ".index(pl)
                            off[a] = pos[a] - pv
                            named = True
                        elif pl == "E":
                            e = pv
                            named = True
                    if not named:
                        off, e = list(pos), 0.0
                elif l == "M" and c == 82:
                    rel_e = False
                elif l == "M" and c == 83:
                    rel_e = True
    close()
    st["path_lengths"] = paths
    st["layers"] = len(layer_z)
    st["moves"] = moves
    return st


def accel_time(moves, lim):
    """Acceleration-aware print time (s) of `read_gcode`'s move list; the
    model is in the module docs."""
    jerk = [lim["jerk_" + a] for a in AXES]
    amax = [lim["max_accel_" + a] for a in AXES]
    vmax = [lim["max_feed_" + a] for a in AXES]
    total = 0.0
    chain = []  # blocks since the last stop: (L, r, v_nom, a, safe)

    def block(dx, dy, dz, de, f):
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0:
            kind = "accel_extruding" if de > 0 else "accel_travel"
            r = (dx / length, dy / length, dz / length, de / length)
        else:
            length, kind, r = abs(de), "accel_retracting", (0.0, 0.0, 0.0, math.copysign(1.0, de))
        v, a, safe = f, lim[kind], f
        for i in range(4):
            if r[i] != 0.0:
                k = abs(r[i])
                v = min(v, vmax[i] / k)
                a = min(a, amax[i] / k)
        # Marlin 2's safe speed (CLASSIC_JERK): the fastest start from rest
        # with every axis' speed within its jerk.
        safe = v
        for i in range(4):
            if abs(r[i]) * v > jerk[i]:
                safe = min(safe, jerk[i] / abs(r[i]))
        return (length, r, v, a, safe)

    def junction(p, c):
        """Marlin 2's classic-jerk junction speed (planner.cpp)."""
        vj = min(p[2], c[2])
        shrink = vj / p[2]
        v_factor, limited = 1.0, False
        for i in range(4):
            v_exit, v_entry = p[1][i] * p[2] * shrink, c[1][i] * c[2]
            if limited:
                v_exit, v_entry = v_exit * v_factor, v_entry * v_factor
            # Coasting in one direction: the difference; a reversal (or a
            # stop): the larger speed.
            if v_exit > v_entry:
                dv = v_exit - v_entry if (v_entry > 0 or v_exit < 0) else max(v_exit, -v_entry)
            else:
                dv = v_entry - v_exit if (v_entry < 0 or v_exit > 0) else max(-v_exit, v_entry)
            if dv > jerk[i]:
                v_factor *= jerk[i] / dv
                limited = True
        if limited:
            vj *= v_factor
        # Not coasting: both moves may as well start and stop at their safe
        # speeds.
        if p[4] > 0.99 * vj and c[4] > 0.99 * vj:
            vj = c[4]
        return min(vj, p[2], c[2])

    def flush():
        n = len(chain)
        if n == 0:
            return 0.0
        # v[i]: speed at the start of block i; v[n] the end of the chain.
        v = [chain[0][4]] + [junction(chain[i - 1], chain[i]) for i in range(1, n)] + [0.0]
        for i in range(n - 1, -1, -1):  # backward: can slow down in time
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * chain[i][3] * chain[i][0]))
        for i in range(n):  # forward: can speed up in time
            v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * chain[i][3] * chain[i][0]))
        t = 0.0
        for i, (length, _, vc, a, _) in enumerate(chain):
            v0, v1 = min(v[i], vc), min(v[i + 1], vc)
            d_acc, d_dec = (vc * vc - v0 * v0) / (2 * a), (vc * vc - v1 * v1) / (2 * a)
            if d_acc + d_dec <= length:
                t += (vc - v0) / a + (vc - v1) / a + (length - d_acc - d_dec) / vc
            else:
                vp = math.sqrt(max((2 * a * length + v0 * v0 + v1 * v1) / 2, max(v0, v1) ** 2))
                t += (vp - v0) / a + (vp - v1) / a
        chain.clear()
        return t

    for m in moves:
        if m[0] == "stop":
            total += flush() + m[1]
        else:
            chain.append(block(*m))
    return total + flush()


def self_test():
    """Checks `accel_time` and `read_gcode` against hand-worked cases."""
    import tempfile
    lim, a = LIMITS, LIMITS["accel_travel"]
    close = lambda got, want, what: abs(got - want) < 1e-9 or sys.exit(
        f"self-test {what}: got {got}, want {want}")
    # 100 mm along X at 50 mm/s: starts at the X jerk (10 mm/s), ends at rest.
    one = 40 / a + 50 / a + (100 - 2400 / (2 * a) - 2500 / (2 * a)) / 50
    close(accel_time([(100, 0, 0, 0, 50.0)], lim), one, "one move")
    close(accel_time([(50, 0, 0, 0, 50.0), (50, 0, 0, 0, 50.0)], lim), one, "collinear halves")
    # A right-angle corner: X stops, Y starts, so the junction is the jerk, 10 mm/s.
    first = 2 * 40 / a + (50 - 2 * 2400 / (2 * a)) / 50
    close(accel_time([(50, 0, 0, 0, 50.0), (0, 50, 0, 0, 50.0)], lim),
          first + one - 50 / 50, "corner")
    # A stop in between: two moves from rest and back.
    close(accel_time([(100, 0, 0, 0, 50.0), ("stop", 2.0), (100, 0, 0, 0, 50.0)], lim),
          2 * one + 2.0, "dwell")
    text = ("G28\nG90\nM83\nG1 X10 Y0 F600\nG1 X20 E1\nG1 X30 E1\nG1 E-1 F2100\nG1 E-0.5\n"
            "G0 X40 F6000\nG1 E1.5 F2100\nG1 X45 E0.5\nG1 E-1\nG0 X0\nG1 Y5 E1 ; prime+move\n")
    with tempfile.NamedTemporaryFile("w", suffix=".gcode", delete=False) as f:
        f.write(text)
    try:
        st = read_gcode(f.name)
    finally:
        os.unlink(f.name)
    if st["path_lengths"] != [20.0, 5.0, 5.0] or st["retractions"] != 2 or st["travel_moves"] != 3:
        sys.exit(f"self-test read_gcode: paths {st['path_lengths']}, retractions "
                 f"{st['retractions']}, travel moves {st['travel_moves']}")
    print("self-test passed")


def slicer_estimate(path):
    """PrusaSlicer's own estimate (normal mode) from its G-code, seconds."""
    with open(path, errors="replace") as f:
        for line in f:
            if "estimated printing time (normal mode)" in line:
                text = line.split("=", 1)[1]
                units = {"d": 86400, "h": 3600, "m": 60, "s": 1}
                return float(sum(int(n) * units[u] for n, u in re.findall(r"(\d+)([dhms])", text)))
    return None


def slicer_version(path):
    with open(path, errors="replace") as f:
        m = re.match(r"; generated by PrusaSlicer (\S+)", f.readline())
    return m.group(1) if m else "unknown"


# ---------------------------------------------------------------- a case


def prusa_command(exe, stl, out, width, height, prof, speeds, lim):
    m, sp, rt, tp = prof["machine"], prof["speed"], prof["retraction"], prof["temperature"]
    bx, by = m["bed_x"], m["bed_y"]
    g = lambda v: f"{v:.6g}"
    cmd = [exe, "--export-gcode", "-o", out,
           "--nozzle-diameter", g(m["nozzle_diameter"]),
           "--filament-diameter", g(m["filament_diameter"]),
           "--layer-height", f"{height:.6f}", "--first-layer-height", f"{height:.6f}"]
    for k in ["extrusion-width", "first-layer-extrusion-width", "perimeter-extrusion-width",
              "external-perimeter-extrusion-width", "infill-extrusion-width",
              "solid-infill-extrusion-width", "top-infill-extrusion-width"]:
        cmd += [f"--{k}", g(width)]
    cmd += ["--fill-density", "100%", "--fill-pattern", "rectilinear",
            "--top-fill-pattern", "rectilinear", "--bottom-fill-pattern", "rectilinear",
            "--perimeters", "1", "--skirts", "0",
            "--bed-shape", f"0x0,{g(bx)}x0,{g(bx)}x{g(by)},0x{g(by)}",
            "--center", f"{g(bx / 2)},{g(by / 2)}",
            "--gcode-flavor", "marlin2",
            "--temperature", str(tp["nozzle"]), "--first-layer-temperature", str(tp["nozzle"]),
            "--bed-temperature", str(tp["bed"]), "--first-layer-bed-temperature", str(tp["bed"])]
    if speeds == "profile":
        for k in ["perimeter-speed", "external-perimeter-speed", "small-perimeter-speed",
                  "infill-speed", "solid-infill-speed", "top-solid-infill-speed",
                  "gap-fill-speed", "bridge-speed"]:
            cmd += [f"--{k}", g(sp["print"])]
        cmd += ["--first-layer-speed", g(sp["first_layer"]), "--travel-speed", g(sp["travel"]),
                "--travel-speed-z", g(sp["z"]),
                "--max-volumetric-speed", g(sp["max_volumetric_flow"]),
                "--retract-length", g(rt["length"]), "--retract-speed", g(rt["speed"]),
                "--retract-lift", g(rt["z_hop"]), "--retract-before-travel", g(rt["min_travel"])]
    # The time model's limits, for PrusaSlicer's own estimate (not written
    # to the file: machine_limits_usage stays time_estimate_only).
    cmd += ["--machine-max-acceleration-extruding", g(lim["accel_extruding"]),
            "--machine-max-acceleration-travel", g(lim["accel_travel"]),
            "--machine-max-acceleration-retracting", g(lim["accel_retracting"])]
    for a in AXES:
        cmd += [f"--machine-max-acceleration-{a}", g(lim["max_accel_" + a]),
                f"--machine-max-feedrate-{a}", g(lim["max_feed_" + a]),
                f"--machine-max-jerk-{a}", g(lim["jerk_" + a])]
    return cmd + [stl]


def source_args(vdpg, work, case, builtin):
    """(vdpg source arguments, description) of a case name."""
    if case in builtin:
        return ["--case", case], f"`--case {case}`"
    if case in OPTIMISE:
        field = os.path.join(work, case, case + ".vti")
        run([vdpg, "optimize", "--case", case, "-o", field],
            log=os.path.join(work, case, "optimize.log"))
        return ["--field", field], f"`vdpg optimize --case {case}` field"
    if os.path.isfile(case):
        return ["--field", os.path.abspath(case)], f"field file `{case}`"
    raise Failure(f"{case}: not a built-in case ({', '.join(sorted(builtin))}), "
                  f"an optimise load case ({', '.join(sorted(OPTIMISE))}) or a field file")


def check_same(name, ours, rust):
    """Our reading of a file against vdpg's reader: the same figures."""
    g = rust["gcode"]
    pairs = [("paths", len(ours["path_lengths"]), rust["path_count"]),
             ("road length", sum(ours["path_lengths"]), rust["total_length"]),
             ("extrusion moves", ours["extrusion_moves"], g["extrusion_moves"]),
             ("travel moves", ours["travel_moves"], g["travel_moves"]),
             ("travel length", ours["travel_length"], g["travel_length"]),
             ("filament", ours["filament_length"], g["filament_length"]),
             ("acceleration-free time", ours["motion_time_seconds"], g["motion_time_seconds"])]
    for what, a, b in pairs:
        if abs(a - b) > 1e-6 * max(1.0, abs(b)):
            raise Failure(f"{name}: this script reads {what} {a} where vdpg metrics reads {b}; "
                          "the two G-code readers disagree")


def figures(stats, met, lim):
    lengths = stats["path_lengths"]
    total = sum(lengths)
    share = lambda cap: sum(l for l in lengths if l < cap) / total if total > 0 else None
    return {
        "layers": stats["layers"],
        "paths": len(lengths),
        "road_length_mm": total,
        "starts_per_m": len(lengths) / (total / 1000.0) if total > 0 else None,
        "median_path_mm": statistics.median(lengths) if lengths else None,
        "road_in_paths_lt_5mm": share(5.0),
        "road_in_paths_lt_20mm": share(20.0),
        "retractions": stats["retractions"],
        "travel_mm": met["gcode"]["travel_length"],
        "filament_mm": met["gcode"]["filament_length"],
        "time_accel_free_s": met["gcode"]["motion_time_seconds"],
        "time_accel_s": accel_time(stats["moves"], lim),
        "coverage": met["coverage"],
        "overlap": met["overlap"],
        "over_deposition": met["over_deposition"],
        "outside_solid_share": met["outside_solid_volume"] / met["solid_volume"],
        # Against each solid (the headline figures above are the voxel
        # solid's: `vdpg metrics` runs with the default plan.solid).
        "smooth_solid_volume": met["smooth"]["solid_volume"],
        "coverage_smooth": met["smooth"]["coverage"],
        "over_deposition_smooth": met["smooth"]["over_deposition"],
        "outside_smooth_share": met["smooth"]["outside_solid_volume"] / met["smooth"]["solid_volume"],
        "min_spacing_mm": met["min_spacing"],
        "alignment_error_deg": met["alignment_error_deg"],
        "alignment_within_10deg": met.get("alignment_within_10deg"),
    }


def do_case(a, prof, lim, builtin, case):
    d = os.path.join(a.work, os.path.basename(case))
    os.makedirs(d, exist_ok=True)
    src, desc = source_args(a.vdpg, a.work, case, builtin)
    p = lambda n: os.path.join(d, n)
    run([a.vdpg, "export-stl", *src, "-o", p("solid.stl"), "-q"])
    plan = [a.vdpg, "plan", *src, "--printer", a.printer, "--summary", p("summary.json"),
            "--no-metrics", "-q"]
    try:
        run(plan + ["-o", p("vdpg.gcode"), "--baseline-gcode", p("baseline.gcode")])
    except Failure:
        # vdpg writes G-code only for flat layers: plan again without it to
        # see whether that is why.
        run(plan)
        if json.load(open(p("summary.json")))["layout"].get("kind") == "layered":
            raise
    for name, sets in VARIANTS.items():
        extra = [w for kv in sets for w in ("--set", kv)]
        run([a.vdpg, "plan", *src, "--printer", a.printer, "--no-metrics", "-q", *extra,
             "-o", p(name + ".gcode")])
    summary = json.load(open(p("summary.json")))
    layout = summary["layout"]
    if layout.get("kind") != "layered":
        return {"case": case, "source": desc, "left_out": f"the plan is not layered planar "
                f"(layout kind {layout.get('kind')!r})"}
    height = layout["layer_height"]
    heights = set()
    for line in open(p("vdpg.gcode")):
        if line.startswith(";HEIGHT:"):
            heights.add(float(line[8:]))
    if not heights or any(abs(h - height) > 6e-4 for h in heights):
        raise Failure(f"{case}: the summary's layer height {height} does not match the G-code's "
                      f";HEIGHT: {sorted(heights)}")
    width = summary["plan"]["d_sep"]
    cmd = prusa_command(a.prusa_slicer, p("solid.stl"), p("slicer.gcode"), width, height,
                        prof, a.slicer_speeds, lim)
    run(cmd, log=p("slicer.log"))
    if not os.path.isfile(p("slicer.gcode")) or os.path.getsize(p("slicer.gcode")) == 0:
        raise Failure(f"{case}: PrusaSlicer wrote no G-code (see {p('slicer.log')})")
    out = {"case": case, "source": desc, "layer_height_mm": height, "road_width_mm": width,
           "layers_planned": layout["layers"], "slicer_command": shlex.join(cmd),
           "slicer_version": slicer_version(p("slicer.gcode")), "generators": {}}
    for name, _ in GENERATORS:
        gcode = p(name + ".gcode")
        cmd = [a.vdpg, "metrics", *src, "--printer", a.printer, "--gcode", gcode, "--json"]
        if name == "slicer":
            cmd += ["--offset", "fit"]
        met = json.loads(run(cmd))
        json.dump(met, open(p(name + ".metrics.json"), "w"), indent=1)
        stats = read_gcode(gcode)
        check_same(gcode, stats, met)
        json.dump({k: v for k, v in stats.items() if k != "moves"},
                  open(p(name + ".gcode.json"), "w"), indent=1)
        fig = figures(stats, met, lim)
        fig["slicer_estimate_s"] = slicer_estimate(gcode) if name == "slicer" else None
        fig["solid_volume_mm3"] = met["solid_volume"]
        out["generators"][name] = fig
    json.dump(out, open(p("figures.json"), "w"), indent=1)
    return out


# ---------------------------------------------------------------- tables


def pct(v, sign=False):
    return "n/a" if v is None else (f"{100 * v:+.2f} %" if sign else f"{100 * v:.2f} %")


def num(v, fmt):
    return "n/a" if v is None else format(v, fmt)


def minutes(s):
    return "—" if s is None else f"{s / 60:.1f}"


ROWS = [
    ("layers", lambda f: str(f["layers"])),
    ("extruded paths", lambda f: str(f["paths"])),
    ("road length (mm)", lambda f: f"{f['road_length_mm']:.0f}"),
    ("path starts / m of road", lambda f: num(f["starts_per_m"], ".1f")),
    ("median path length (mm)", lambda f: num(f["median_path_mm"], ".1f")),
    ("road in paths < 5 mm", lambda f: pct(f["road_in_paths_lt_5mm"])),
    ("road in paths < 20 mm", lambda f: pct(f["road_in_paths_lt_20mm"])),
    ("retractions", lambda f: str(f["retractions"])),
    ("travel (mm)", lambda f: f"{f['travel_mm']:.0f}"),
    ("print time, PrusaSlicer's estimate (min)", lambda f: minutes(f["slicer_estimate_s"])),
    ("print time, acceleration-aware (min)", lambda f: minutes(f["time_accel_s"])),
    ("print time, acceleration-free (min)", lambda f: minutes(f["time_accel_free_s"])),
    ("coverage", lambda f: pct(f["coverage"])),
    ("overlap", lambda f: pct(f["overlap"])),
    ("over-deposition (volume)", lambda f: pct(f["over_deposition"], sign=True)),
    ("outside the solid (% of the solid)", lambda f: pct(f["outside_solid_share"])),
    ("coverage of the smooth solid", lambda f: pct(f["coverage_smooth"])),
    ("over-deposition, smooth solid", lambda f: pct(f["over_deposition_smooth"], sign=True)),
    ("outside the smooth solid", lambda f: pct(f["outside_smooth_share"])),
    ("minimum spacing (mm)", lambda f: num(f["min_spacing_mm"], ".4f")),
    ("alignment error (°)", lambda f: num(f["alignment_error_deg"], ".2f")),
    ("road within 10° of the field", lambda f: pct(f["alignment_within_10deg"])),
]


def table(c):
    if "left_out" in c:
        return f"**{c['case']}** ({c['source']}): left out — {c['left_out']}.\n"
    g = c["generators"]
    solid = g["vdpg"]["solid_volume_mm3"]
    smooth = g["vdpg"]["smooth_solid_volume"]
    lines = [f"**{c['case']}** ({c['source']}; solid {solid:.0f} mm³, smooth solid {smooth:.0f} mm³; "
             f"{c['layers_planned']} layers of {c['layer_height_mm']:.4f} mm, "
             f"road {c['road_width_mm']:.2f} mm)", ""]
    names = [label if k != "slicer" else f"PrusaSlicer {c['slicer_version']}"
             for k, label in GENERATORS]
    lines.append("| figure | " + " | ".join(names) + " |")
    lines.append("|---|" + "---:|" * len(names))
    for label, f in ROWS:
        lines.append(f"| {label} | " + " | ".join(f(g[k]) for k, _ in GENERATORS) + " |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vdpg", default="target/release/vdpg")
    ap.add_argument("--work", default="/tmp/vdpg-slicer-compare")
    ap.add_argument("--printer", default="config/printers/generic-175-08.toml",
                    help="printer profile of the plan, the metrics and PrusaSlicer's settings")
    ap.add_argument("--prusa-slicer", default="prusa-slicer")
    ap.add_argument("--slicer-speeds", choices=["profile", "own"], default="profile",
                    help="PrusaSlicer's speeds and retraction: the profile's (default) or its own")
    ap.add_argument("--limit", action="append", default=[], metavar="KEY=VALUE",
                    help="a machine limit of the time model, e.g. accel_extruding=1000 "
                         f"(keys: {', '.join(LIMITS)})")
    ap.add_argument("--self-test", action="store_true",
                    help="check the time model and the G-code reading on hand-worked cases, and exit")
    ap.add_argument("cases", nargs="*", default=CASES)
    a = ap.parse_args()
    if a.self_test:
        self_test()
        return
    lim = dict(LIMITS)
    for kv in a.limit:
        k, _, v = kv.partition("=")
        try:
            val = float(v)
        except ValueError:
            val = None
        if k not in lim or val is None or not (math.isfinite(val) and val > 0):
            sys.exit(f"--limit {kv}: want KEY=VALUE, a positive number, KEY one of {', '.join(lim)}")
        lim[k] = val
    a.vdpg = os.path.abspath(a.vdpg)
    if not os.access(a.vdpg, os.X_OK):
        sys.exit(f"{a.vdpg}: no vdpg binary (cargo build --release, or pass --vdpg PATH)")
    try:
        prof = tomllib.load(open(a.printer, "rb"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        sys.exit(f"--printer {a.printer}: {err}")
    if shutil.which(a.prusa_slicer) is None:
        if a.prusa_slicer != "prusa-slicer" or os.geteuid() != 0:
            sys.exit(f"{a.prusa_slicer}: not found (Debian: apt-get install prusa-slicer)")
        print("installing prusa-slicer (apt-get)", file=sys.stderr)
        subprocess.run(["apt-get", "install", "-y", "--no-install-recommends", "prusa-slicer"],
                       check=True, env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    os.makedirs(a.work, exist_ok=True)
    builtin = set(run([a.vdpg, "cases"]).split())
    print("`" + shlex.join(["scripts/slicer-compare.py", *sys.argv[1:]]) + "`")
    print()
    print(f"{datetime.date.today().isoformat()}, printer profile `{a.printer}`, PrusaSlicer speeds: "
          f"{'the profile' if a.slicer_speeds == 'profile' else 'its own'}; time-model limits "
          + ", ".join(f"{k} {v:g}" for k, v in lim.items()) + ".")
    print(flush=True)
    results, failed = [], []
    for case in a.cases:
        try:
            c = do_case(a, prof, lim, builtin, case)
        except (Failure, OSError, KeyError, ValueError) as err:
            print(f"{case}: FAILED: {err}", file=sys.stderr)
            failed.append(case)
            continue
        results.append(c)
        print(table(c), flush=True)
    json.dump({"command": sys.argv, "limits": lim, "cases": results},
              open(os.path.join(a.work, "figures.json"), "w"), indent=1)
    if failed:
        sys.exit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
