#!/usr/bin/env bash
# Fault-injection soak of the three-process pipeline (docs/reliability.md,
# "Fault-injection soak"): RUNS runs of producer, daemon and streamer on a
# small field, each run SIGKILLing one of them (chosen from SEED) at a
# random moment and restarting it, then checking the streamer's G-code
# byte for byte and path by path against `vdpg plan`, and that no shared
# memory of the run's prefix is left.
#
#   scripts/soak.sh [RUNS [SEED]]     # default 50 runs, seed 1
#
# Prints one line per run and a summary (kills per process, producer
# reruns); exits non-zero at the first failing run, with its logs.
# The same runs are reproduced by the same seed.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-50}
seed=${2:-1}
case $runs$seed in *[!0-9]*) echo "usage: $0 [RUNS [SEED]] (numbers)" >&2; exit 2 ;; esac
VDPG_SOAK_RUNS=$runs VDPG_SOAK_SEED=$seed \
    cargo test --release --test integration -- soak::soak_long --ignored --exact --nocapture
