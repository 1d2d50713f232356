#!/usr/bin/env bash
# Builds everything and flies the default flight in SITL (two processes over UDP), writing the
# summary to out/summary.json: by default the default mission (missions/examples/default.plan),
# uploaded over the MAVLink mission protocol, armed, flown and landed, with the flight log (MCAP)
# in out/logs. Any arguments replace the
# default flight and go to `sitl`,
# e.g. scripts/fly.sh --scenario box --vehicle qball-x4 --controller se3
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace
if [ "$#" -eq 0 ]; then
  set -- --mission missions/examples/default.plan --data-dir out/data --log-dir out/logs
fi
exec ./target/release/sitl --summary-json out/summary.json "$@"
