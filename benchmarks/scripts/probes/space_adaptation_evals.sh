#!/usr/bin/env bash
# Seed 0 on the 30-step space task: phase 2 and latent_hist's evaluations in one lane, latent_env's and latent's in
# the other (1,000 held-out episodes; the drift comparison 500).
set -u
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
R=outputs/reproduce_space/runs
H=outputs/adapt/latent_hist_seed0
E=outputs/space_h30/evals
D="gravity_z=-9.81@8"
mkdir -p $E
ev() { [ -f "$2/summary.json" ] || adaptgrasp eval "$1" --out "$2" "${@:3}" > "$2.log" 2>&1; }
lane_a() {
  until [ -f $H/summary.json ]; do sleep 15; done
  [ -f $H/adaptation/adapt.json ] || adaptgrasp adapt $H > outputs/space_h30/adapt.log 2>&1
  ev $H $E/latent_hist_estimated --episodes 1000 --e-mode estimated
  ev $H $E/latent_hist_true --episodes 1000
  ev $H $E/drift_reset --episodes 500 --drift $D --e-mode reset
  ev $H $E/drift_true --episodes 500 --drift $D
  ev $H $E/drift_estimated --episodes 500 --drift $D --e-mode estimated
  echo a > $E/DONE_A
}
lane_b() {
  until [ -f $R/latent_env_seed0/summary.json ] && [ -f $R/latent_seed0/summary.json ]; do sleep 15; done
  ev $R/latent_env_seed0 $E/latent_env --episodes 1000 --oracle
  ev $R/latent_seed0 $E/latent --episodes 1000
  ev $R/latent_env_seed0 $E/latent_env_stale --episodes 1000 --e-mode stale
  ev $H $E/latent_hist_zero --episodes 1000 --e-mode zero
  echo b > $E/DONE_B
}
lane_a &
lane_b &
wait
