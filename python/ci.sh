#!/usr/bin/env bash
# The Python package's check (docs/python.md), run by .ci/run after the Rust tests: a fresh
# virtual environment with maturin, pytest, the libraries the tests read tables with and Dask
# (the distributed-mining test starts a LocalCluster, docs/scale.md), the
# wheel built (debug profile: it reuses what `cargo test --workspace` compiled) and installed,
# then pytest against the `dfr` binary and the stock plugins of the same build.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
    sudo=()
    if [ "$(id -u)" -ne 0 ]; then sudo=(sudo); fi
    "${sudo[@]}" apt-get update -qq
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv
fi
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
python3 -m venv "$scratch/venv"
py="$scratch/venv/bin/python"
"$py" -m pip install --quiet --disable-pip-version-check \
    maturin pytest numpy pyarrow polars pandas scikit-learn "dask[distributed]"
# `cargo test` builds the plugins as test artifacts only; the tests load the built libraries.
cargo build --workspace --locked
"$scratch/venv/bin/maturin" build --locked -m python/Cargo.toml -i "$py" --out "$scratch/wheels"
"$py" -m pip install --quiet --disable-pip-version-check --no-deps "$scratch"/wheels/dfr-*.whl
DFR_BIN="$PWD/target/debug/dfr" DFR_PLUGIN_PATH="$PWD/target/debug" \
    "$py" -m pytest -q python/tests
