#!/usr/bin/env bash
# The whole test suite, exactly as CI runs it (.ci/run calls this script).
# Needs only the Rust toolchain; builds the release binaries the end-to-end tests launch.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "== python"
# Real clients (pymavlink, MAVSDK classic and native, MAVProxy) and the independent MCAP
# reader for the end-to-end tests, pinned in tests/python/requirements.txt, in an ignored venv.
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install -q --disable-pip-version-check -r tests/python/requirements.txt
echo "== format";  cargo fmt --all -- --check
echo "== build";   cargo build --release --workspace --all-targets
echo "== lint";    cargo clippy --release --workspace --all-targets -q -- -D warnings
# The tests' scratch files (work directories, flight logs, data directories) go under target/
# rather than piling up in /tmp: wiped at the start of each run, kept after it for a look at
# a failure.
export TMPDIR="$PWD/target/test-tmp"
rm -rf "$TMPDIR" && mkdir -p "$TMPDIR"
echo "== test";    cargo test --release --workspace
