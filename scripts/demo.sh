#!/usr/bin/env bash
# Set up if needed, then run the scripted-controller demo (success table, video, snapshot sheet).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
exec .venv/bin/adaptgrasp demo "$@"
