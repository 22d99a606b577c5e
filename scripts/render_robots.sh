#!/usr/bin/env bash
# The figures of docs/robots.md for every example robot file in config/robots/:
#   docs/robots/<name>.png            pcr render at its default tensions (a valid file the statics
#                                     solver refuses would be drawn unloaded)
#   docs/robots/<name>_workspace.png  pcr workspace at its defaults (400 support directions, 4000 random
#                                     tension vectors, tensions in [0.5, 20] N); the summary (volume,
#                                     bounds) in out/robots/<name>_workspace/workspace.json
# Run from the repository root with the package installed (./run.sh setup):
#   scripts/render_robots.sh
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p docs/robots
for file in config/robots/*.yaml; do
    name="$(basename "$file" .yaml)"
    pcr render --robot "$file" --out "docs/robots/$name.png" --title "$name ($file)"
    pcr workspace --robot "$file" --out "out/robots/${name}_workspace" --no-progress
    cp "out/robots/${name}_workspace/workspace.png" "docs/robots/${name}_workspace.png"
done
