#!/usr/bin/env bash
# End-to-end test of `vdpg send --to octoprint:` against a real OctoPrint
# (PyPI, 1.11.8) on 127.0.0.1 with its bundled virtual printer: upload and
# print a short G-code file, poll the job to completion, then check from
# the virtual printer's serial log that every line arrived, once, in order.
#
#   scripts/octoprint-e2e.sh            # venv in target/octoprint-venv
#   VDPG_OCTOPRINT_VENV=DIR scripts/octoprint-e2e.sh
#
# Needs python3 with venv, gcc and the Python headers (netifaces compiles).
# The first run installs OctoPrint (~76 packages, 1-2 min); later runs
# reuse the venv. Nothing leaves loopback: the plugins that phone home are
# disabled in the generated config.yaml.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VDPG_OCTOPRINT_VENV:-target/octoprint-venv}"
# A free loopback port unless one is given.
PORT="${VDPG_OCTOPRINT_PORT:-$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')}"
step() { printf '== %s (%s)\n' "$1" "$(date -u +%H:%M:%S)"; }

step "OctoPrint in $VENV"
if [ ! -x "$VENV/bin/octoprint" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet octoprint==1.11.8
fi
"$VENV/bin/octoprint" --version

step "vdpg"
cargo build --release --quiet
VDPG="$PWD/target/release/vdpg"

BASE="$(mktemp -d)"
SERVER_PID=""
cleanup() {
  local rc=$?
  if [ "$rc" -ne 0 ] && [ -f "$BASE/server.out" ]; then
    echo "--- OctoPrint output (last 30 lines)"; tail -30 "$BASE/server.out"
  fi
  if [ -n "$SERVER_PID" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
    kill -TERM "$SERVER_PID"
    wait "$SERVER_PID" || true
  fi
  rm -rf "$BASE"
}
trap cleanup EXIT

KEY="$(python3 -c 'import secrets; print(secrets.token_hex(16))')"
cat > "$BASE/config.yaml" <<YAML
server:
  host: 127.0.0.1
  port: $PORT
  firstRun: false
  onlineCheck: {enabled: false}
  pluginBlacklist: {enabled: false}
  pythonEolCheck: {enabled: false}
serial:
  autoconnect: false
gcodeAnalysis:
  runAt: never
plugins:
  _disabled: [announcements, softwareupdate, tracking, discovery, errortracking, achievements, backup, pluginmanager, health_check, firmware_check, file_check, pi_support]
  virtual_printer: {enabled: true, simulated_errors: [], waitInterval: 0.2}
YAML
"$VENV/bin/octoprint" --basedir "$BASE" user add vdpg --password "$KEY" --admin >/dev/null
# No CLI for API keys: set one on the user before the server starts.
python3 - "$BASE/users.yaml" "$KEY" <<'PY'
import sys
path, key = sys.argv[1], sys.argv[2]
text = open(path).read()
assert "  apikey: null\n" in text, text
open(path, "w").write(text.replace("  apikey: null\n", f"  apikey: {key}\n", 1))
PY

step "server on 127.0.0.1:$PORT"
"$VENV/bin/octoprint" --basedir "$BASE" serve --host 127.0.0.1 --port "$PORT" --iknowwhatimdoing \
  >"$BASE/server.out" 2>&1 &
SERVER_PID=$!

# The G-code: 300 short moves, comments and blank lines (stripped by
# OctoPrint before sending, as by vdpg's serial sink).
GCODE="$BASE/e2e.gcode"
{
  echo "; vdpg octoprint e2e"
  echo "G28"
  echo "G90"
  for i in $(seq 0 299); do
    echo "G1 X$((i % 50)).$((i % 10)) Y$((i % 37)) F6000 ; move $i"
    [ $((i % 100)) -eq 0 ] && echo ""
  done
  echo "M84"
} > "$GCODE"

export OCTOPRINT_API_KEY="$KEY"
python3 - "$PORT" "$KEY" "$VDPG" "$GCODE" "$BASE" <<'PY'
import http.client, json, subprocess, sys, time, urllib.request, urllib.error
port, key, vdpg, gcode, base = sys.argv[1:6]
url = f"http://127.0.0.1:{port}"

def call(method, path, body=None):
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url + path, data=data, method=method,
                                 headers={"X-Api-Key": key, "Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        raw = r.read()
        return r.status, (json.loads(raw) if raw else None)

t0 = time.time()
while True:
    try:
        if call("GET", "/api/version")[0] == 200:
            break
    except (urllib.error.URLError, ConnectionError, http.client.HTTPException):
        pass
    if time.time() - t0 > 60:
        sys.exit("OctoPrint did not come up within 60 s")
    time.sleep(0.2)
print(f"server up after {time.time() - t0:.1f} s")

# A wrong key is refused, and the sink reports the host's answer. (For a
# multipart POST, OctoPrint 1.11.8 answers a wrong key with 400 "CSRF
# validation failed": without a valid key it treats the request as a
# browser's.)
bad = subprocess.run([vdpg, "send", gcode, "--to", url.replace("http", "octoprint:http", 1)],
                     env={"OCTOPRINT_API_KEY": "wrong", "PATH": "/usr/bin:/bin"},
                     capture_output=True, text=True)
assert bad.returncode == 1 and ("403" in bad.stderr or "CSRF" in bad.stderr), bad.stderr
print("wrong API key refused:", " ".join(bad.stderr.split()))

call("POST", "/api/connection", {"command": "connect", "port": "VIRTUAL"})
t0 = time.time()
while call("GET", "/api/connection")[1]["current"]["state"] != "Operational":
    if time.time() - t0 > 30:
        sys.exit("virtual printer not operational within 30 s")
    time.sleep(0.2)
print("virtual printer operational")

t0 = time.time()
up = subprocess.run([vdpg, "send", gcode, "--to", "octoprint:" + url, "--name", "vdpg-e2e.gcode", "--print"],
                    capture_output=True, text=True)
print(up.stderr.strip())
assert up.returncode == 0, up.stderr

while True:
    job = call("GET", "/api/job")[1]
    done = job["progress"]["completion"]
    if job["state"] == "Operational" and done is not None and done >= 100.0:
        break
    if time.time() - t0 > 120:
        sys.exit(f"print not finished within 120 s: {job}")
    time.sleep(0.2)
print(f"print finished {time.time() - t0:.1f} s after the upload")
info = call("GET", "/api/files/local/vdpg-e2e.gcode")[1]
print("prints:", info.get("prints"))
assert info["prints"]["success"] >= 1, info

# What reached the printer: the serial log from the last M110 N0 (each
# line once per log handler; one connect here, so once).
log = open(f"{base}/logs/plugin_virtual_printer_serial.log").read().splitlines()
sent = []
for l in log:
    # What the virtual printer received: "<date> <<< N12 G1 X1 Y2*34"
    # (">>>" lines are its answers).
    if "<<< " not in l:
        continue
    t = l.split("<<< ", 1)[1].strip()
    if t.startswith("N") and "*" in t:
        body = t.split("*", 1)[0]
        n, _, cmd = body.partition(" ")
        sent.append((int(n[1:]), cmd.strip()))
if not any(c.startswith("M110") for _, c in sent):
    sys.exit("no M110 in the serial log; its first lines:\n" + "\n".join(log[:15]))
start = max(i for i, (_, c) in enumerate(sent) if c.startswith("M110"))
cmds = [c for n, c in sent[start + 1:]]
want = []
for l in open(gcode).read().splitlines():
    c = l.split(";", 1)[0].strip()
    if c:
        want.append(c)
# OctoPrint adds its own M105 temperature polls and an M400/M114 on finish;
# keep the file's commands in order and check them.
got = [c for c in cmds if c in set(want)]
assert got == want, f"{len(got)} of {len(want)} lines arrived in order; first difference at " \
    f"{next(i for i in range(min(len(got), len(want))) if got[i] != want[i]) if got[:len(want)] != want else len(got)}"
print(f"serial log: all {len(want)} lines arrived once, in order (from the last M110, "
      f"{len(cmds) - len(got)} lines of OctoPrint's own)")
call("POST", "/api/connection", {"command": "disconnect"})
PY
step "stopping the server"
kill -TERM "$SERVER_PID"
wait "$SERVER_PID"
echo "server exit $?"
SERVER_PID=""
step "done"
