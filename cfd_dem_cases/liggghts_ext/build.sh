#!/usr/bin/env bash
# Placeholder until the LIGGGHTS extension lands: nothing to build yet.
set -euo pipefail
mkdir -p "$(dirname "$0")/build"
touch "$(dirname "$0")/build/.built"
