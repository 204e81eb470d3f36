#!/usr/bin/env bash
# Issue 54, seed 0: the everyday-trained latent_env (`reproduce --preset everyday --variants latent_env --seeds 0`)
# beside the default-trained one, on the same episodes: third-party YCB and the flat/thin and small/irregular
# families with the e-aware oracle paired, held-out seeds and families without it.
set -u
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
N=outputs/reproduce_everyday/runs/latent_env_seed0
B=outputs/reproduce_default/runs/latent_env_seed0
E=outputs/evals_everyday
mkdir -p $E
ev() { [ -f "$2/summary.json" ] || adaptgrasp eval "$1" --out "$2" "${@:3}" > "$2.log" 2>&1; }
until [ -f $N/summary.json ] && python -c "import json,sys; sys.exit(json.load(open('$N/summary.json'))['steps'] < 300000)"; do sleep 30; done
ev $N $E/everyday_ycb --objects ycb --episodes 500 --oracle
ev $N $E/everyday_flat_thin --objects flat_thin --episodes 300 --oracle
ev $N $E/everyday_held_out_seeds --objects held_out_seeds --episodes 1000
ev $N $E/everyday_held_out_families --objects held_out_families --episodes 1000
ev $N $E/everyday_small_irregular --objects small_irregular --episodes 300 --oracle
ev $B $E/default_small_irregular --objects small_irregular --episodes 300 --oracle
# the default run on held-out seeds and families (same episodes): default_latent_env_seed0_held_out_{seeds,families}
for o in held_out_seeds held_out_families; do ev $B $E/default_latent_env_seed0_$o --objects $o --episodes 1000; done
echo done > $E/DONE
