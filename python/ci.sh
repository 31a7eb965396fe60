#!/usr/bin/env bash
# The Python package's check (docs/python.md), run by .ci/run after the Rust tests: a fresh
# virtual environment with maturin, pytest, the libraries the tests read tables with, Dask (the
# distributed-mining test starts a LocalCluster, docs/scale.md) with s3fs and moto's S3 server, the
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
# Distributed mining from object storage (docs/scale.md): s3fs reads s3:// URLs through fsspec,
# and the test serves a bucket from moto's S3 server on loopback (boto3 creates it). Pinned
# together: s3fs pins the aiobotocore (and so botocore) that boto3 must match.
"$py" -m pip install --quiet --disable-pip-version-check \
    "s3fs==2026.9.0" "moto[server]==5.2.7" "boto3==1.43.117"
# `cargo test` builds the plugins as test artifacts only; the tests load the built libraries.
cargo build --workspace --locked
"$scratch/venv/bin/maturin" build --locked -m python/Cargo.toml -i "$py" --out "$scratch/wheels"
"$py" -m pip install --quiet --disable-pip-version-check --no-deps "$scratch"/wheels/dfr-*.whl
DFR_BIN="$PWD/target/debug/dfr" DFR_PLUGIN_PATH="$PWD/target/debug" \
    "$py" -m pytest -q python/tests
