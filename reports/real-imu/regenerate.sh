#!/bin/sh
# Regenerates reports/real-imu from a fresh clone (run from the workspace root):
#   sh reports/real-imu/regenerate.sh
# Trains the networks that are missing (runs/…; ≈ 3 min each for ansfl, ≈ 1 min for EuRoC on
# 2 cores), then writes one network-only report per split. Real data only; no estimator runs.
# Each report stamps the git commit it was made at, with -dirty when the tree has changes: the
# second and third reports see the first's new files, so commit after each to keep them clean.
set -eu
cargo build --release -p icd-train -p experiments
# ansfl without horizontal_path_13 (the networks here were trained before the repair flag
# existed; see icd-data/splits/ansfl-quadrotor.toml).
mkdir -p ../datasets/ansfl-no13
for d in ../shared/data/ansfl-quadrotor/*; do
  [ "$(basename "$d")" = horizontal_path_13 ] || ln -sfn "$(realpath "$d")" ../datasets/ansfl-no13/
done
train() { # RUN_DIR then icd-train arguments
  run=$1; shift
  [ -f "$run/export/metadata.json" ] || target/release/icd-train --out "$run" "$@"
}
for f in paper body; do
  train runs/ansfl-$f --data ../datasets/ansfl-no13 --split icd-data/splits/ansfl-quadrotor.toml \
      --gt-alignment icd-data/splits/ansfl-quadrotor.alignment.toml --profile $f
  for d in mh01-to-v101 v101-to-mh01; do
    train runs/euroc-$d-$f --data ../shared/data/euroc --split icd-data/splits/euroc-$d.toml --profile $f
  done
done
target/release/experiments network --data ../datasets/ansfl-no13 \
    --split icd-data/splits/ansfl-quadrotor.toml \
    --weights paper=runs/ansfl-paper --weights body=runs/ansfl-body \
    --notes reports/real-imu/sources.md --out reports/real-imu/ansfl
for d in mh01-to-v101 v101-to-mh01; do
  target/release/experiments network --data ../shared/data/euroc --split icd-data/splits/euroc-$d.toml \
      --weights paper=runs/euroc-$d-paper --weights body=runs/euroc-$d-body \
      --notes reports/real-imu/sources.md --out reports/real-imu/euroc-$d
done
