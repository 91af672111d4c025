#!/usr/bin/env bash
# Runs every cargo-fuzz target for SECONDS each (default 60), one after the
# other in a single process (the machine is shared): libFuzzer with a 2 GiB
# RSS limit and a per-target input size cap. New inputs go to
# fuzz/corpus-work/<target>/ (not committed), crashes to
# fuzz/artifacts/<target>/. The committed seeds fuzz/corpus/<target>/ are
# read, never written. Needs the nightly toolchain and cargo-fuzz
# (`cargo install cargo-fuzz`). Prints the executions and crashes of each
# target at the end.
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
secs=${1:-60}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(cargo +nightly fuzz list)
fi
max_len() {
    case $1 in
        ipc_*) echo 4096 ;;
        config_toml | printer_toml) echo 16384 ;;
        *) echo 65536 ;;
    esac
}
cargo +nightly fuzz build
summary=()
for t in "${targets[@]}"; do
    mkdir -p "corpus-work/$t" "artifacts/$t"
    log="artifacts/$t/last-run.log"
    echo "== $t: ${secs}s"
    set +e
    cargo +nightly fuzz run "$t" "corpus-work/$t" "corpus/$t" -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -max_len="$(max_len "$t")" \
        -timeout=10 -print_final_stats=1 2>&1 | tee "$log" | grep -E "^(#[0-9]+ +(INITED|DONE)|==|SUMMARY|Done)" || true
    rc=${PIPESTATUS[0]}
    set -e
    runs=$(grep -oE "stat::number_of_executed_units: *[0-9]+" "$log" | grep -oE "[0-9]+$" || echo "?")
    crashes=$(find "artifacts/$t" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'oom-*' -o -name 'timeout-*' -o -name 'leak-*' \) | wc -l)
    summary+=("$t: ${runs} executions, exit ${rc}, ${crashes} crash/oom/timeout file(s) in fuzz/artifacts/$t")
done
echo "== summary (${secs}s per target)"
printf '%s\n' "${summary[@]}"
