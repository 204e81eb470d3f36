#!/usr/bin/env bash
# Issue 54: the everyday-trained latent_env of one seed (`reproduce --preset everyday --variants latent_env --seeds S`)
# beside the default-trained one of the same seed, on the same episodes: third-party YCB and the flat/thin and
# small/irregular families with the e-aware oracle paired, held-out seeds and families without it.
#     bash benchmarks/scripts/probes/everyday_evals.sh SEED      (waits for the run to reach 300k steps)
# Writes outputs/evals_everyday/seedS/; each evaluation is skipped when its summary.json exists.
set -u
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
S=${1:?usage: everyday_evals.sh SEED}
N=outputs/reproduce_everyday/runs/latent_env_seed$S
B=outputs/reproduce_default/runs/latent_env_seed$S
E=outputs/evals_everyday/seed$S
mkdir -p $E
ev() { [ -f "$2/summary.json" ] || adaptgrasp eval "$1" --out "$2" "${@:3}" > "$2.log" 2>&1; }
until [ -f $N/summary.json ] && python -c "import json,sys; sys.exit(json.load(open('$N/summary.json'))['steps'] < 300000)"; do sleep 30; done
ev $N $E/ycb --objects ycb --episodes 500 --oracle
ev $N $E/flat_thin --objects flat_thin --episodes 300 --oracle
ev $N $E/held_out_seeds --objects held_out_seeds --episodes 1000
ev $N $E/held_out_families --objects held_out_families --episodes 1000
ev $N $E/small_irregular --objects small_irregular --episodes 300 --oracle
ev $B $E/default_small_irregular --objects small_irregular --episodes 300 --oracle
# held_out_seeds draws unseen seeds of the run's own training families; for the default's 6 families the everyday
# policy is evaluated through a copy of its final policy whose config names the task's default families.
C=outputs/everyday_on_default_families/latent_env_seed$S
if [ ! -f $C/final/model.zip ]; then
    mkdir -p $C/final && cp $N/final/model.zip $C/final/
    python -c "import json; c = json.load(open('$N/config.json')); c['task']['object_families'] = []; json.dump(c, open('$C/config.json', 'w'), indent=1)"
fi
ev $C $E/on_default_held_out_seeds --objects held_out_seeds --episodes 1000
for o in held_out_seeds held_out_families; do ev $B $E/default_$o --objects $o --episodes 1000; done
echo done > $E/DONE
