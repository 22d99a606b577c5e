#!/usr/bin/env bash
# The pictures of docs/robots.md: docs/robots/<name>.png for every example robot file in
# config/robots/ (pcr render at its default tensions; a valid file the statics solver refuses
# would be drawn unloaded). Run from the repository root with the package installed (./run.sh setup):
#   scripts/render_robots.sh
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p docs/robots
for file in config/robots/*.yaml; do
    name="$(basename "$file" .yaml)"
    pcr render --robot "$file" --out "docs/robots/$name.png" --title "$name ($file)"
done
