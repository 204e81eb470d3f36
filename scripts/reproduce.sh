#!/usr/bin/env bash
# The main job on defaults: set up if needed, then reproduce the paper's comparison (grammar fit if missing,
# latent_env and latent x 3 seeds, report); resumes where it stopped. `--preset smoke` for a few-minute pass.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
exec .venv/bin/adaptgrasp reproduce "$@"
