"""Regenerate tests/data/statics_reference.npz: equilibria of the closed-chain statics on a fixed
set of seeded tension vectors, recorded with the solver of a given commit (the reference that
tests/test_statics_kernel.py holds later solvers to, 1e-9 m).

    git stash; git checkout <commit>; .venv/bin/python tests/data/make_statics_reference.py; git checkout -

Tension vectors: for each preset, 24 uniform in the bounds (seed 2024), the two box corners and a
warm path of 40 steps uniform in [-0.2, 0.2] N (seed 2025), each solved cold (from rest).
"""

import json
import subprocess
from pathlib import Path

import numpy as np

from pcr_core.closed_chain import ParallelRobot

PRESETS = ("accurate", "paper")


def tension_set(robot):
    lo, hi = robot.tension_bounds
    T = np.random.default_rng(2024).uniform(lo, hi, (24, 9))
    rng = np.random.default_rng(2025)
    path = [rng.uniform(lo, hi)]
    for _ in range(39):
        path.append(np.clip(path[-1] + rng.uniform(-0.2, 0.2, 9), lo, hi))
    return np.vstack([T, lo[None], hi[None], np.array(path)])


def main():
    out = {}
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    for name in PRESETS:
        robot = ParallelRobot.from_preset(name)
        T = tension_set(robot)
        eqs = [robot.solve(t) for t in T]
        out[f"{name}_tensions"] = T
        out[f"{name}_positions"] = np.array([e.position for e in eqs])
        out[f"{name}_rotations"] = np.array([e.rotation for e in eqs])
        out[f"{name}_states"] = np.array([e.state for e in eqs])
        out[f"{name}_converged"] = np.array([e.converged for e in eqs])
    meta = {"commit": commit, "script": "tests/data/make_statics_reference.py"}
    path = Path(__file__).with_name("statics_reference.npz")
    np.savez_compressed(path, metadata=np.array(json.dumps(meta)), **out)
    print(path, meta)


if __name__ == "__main__":
    main()
