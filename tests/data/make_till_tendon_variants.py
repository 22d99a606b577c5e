"""Write tests/data/till_tendon_variants.json (and till_tendon_variants.png): John Till's tendon robot
(straight, helical and converging routing) solved by his own program, the reference issue 19 matches
our statics to (1e-6 of L).

    python tests/data/make_till_tendon_variants.py --peer-cmd BUILD/till_routing_n100 \
        --fine-cmd BUILD/till_routing_n1000 --original-cmd BUILD/cpp2_precise_tight \
        [--out tests/data/till_tendon_variants.json]

(BUILD: the folder you compiled the adapted copies in.)

This script builds nothing: it runs an already-built, adapted copy of his program (``--peer-cmd``,
like ``pcr bench statics --peer-cmd``), never stored in this repository.

His program: github.com/JohnDTill/ContinuumRobotExamples (commit 064f593e1ceb), file
01_Statics/06_Tendon_Robot_Variants/Cpp_2/main.cpp ("Tendon_Nonparallel_Routing": a Cosserat rod
with Rucker-style tendon loads, helical routing, one full turn over L), with the headers of its
Library/ folder (``ode4``: classic RK4 on a fixed grid of 100 nodes; ``solveLevenbergMarquardt``:
shooting on the six base unknowns n_b(0), u(0) from zero, forward-difference Jacobian) and its bundled
Eigen, compiled with ``g++ -O3 -march=native -DNDEBUG``. The adapted copy differs from his main.cpp
only in:

- ``getRouting`` written for any of his three routings: tendon k at psi_k(s) = psi0_k + 2 pi turns s / L
  (psi0 = 0, 90, 180, 270 deg) and radius rho(s) = offset + (tip_offset - offset) s / L, with r, r_s,
  r_ss from these (turns 1: his helical Cpp_2; turns 0: the straight routing of 05_Tendon_Robot/Cpp
  and Cpp_1; turns 0 with tip_offset 0: the converging routing of TendonRobotVariants.tex);
- command-line flags with his values as defaults: ``--tensions t0,t1,t2,t3`` (N), ``--offset``,
  ``--tip-offset`` (m), ``--helix-turns``, ``--gravity-x`` (m/s^2, his gravity is +9.81 along base x),
  ``--tol`` (his LM sum-of-squares tolerance, 1e-12), ``--repeat K``;
- the ode4 node count a compile-time macro TILL_NODES (his 100; a 1000-node build is ``--fine-cmd``);
- main prints, instead of writing centerline.dat for Blender, ``key: values`` lines at 17 digits:
  ``nodes``, ``tolerance``, ``shooting_calls``, ``residual_norm`` (his final 6-vector of tip force and
  moment errors, N and N m), ``guess``, ``tip`` (m), ``tip_R`` (column-major), one ``node:`` line per
  backbone node; with ``--repeat K`` it then times K more cold solves (his zero guess) with
  ``std::clock`` and prints ``Solution rate: <Hz> Hz``, the protocol of ``pcr bench statics --peer-cmd``.

Check of the adaptation, his helical case: his unmodified program with only the output precision
(17 digits) and the LM tolerance (1e-20) changed gives the adapted copy's backbone to 1.1e-12 m at
every node. At his own tolerance (1e-12) the two stop 5e-9 m apart: the LM paths differ in the last
bits and that tolerance leaves the tip up to 1.7e-7 m from the solution over these cases (recorded
per case as ``his_tolerance_change_m``), hence ``tip_m`` at 1e-20.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import statistics
import subprocess
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: his parameters (Cpp_2/main.cpp), SI units
E, G_SHEAR, RADIUS, DENSITY, LENGTH = 200e9, 80e9, 0.001, 8000.0, 0.5
GRAVITY_X = 9.81
OFFSET = 0.01506
PSI0_DEG = (0.0, 90.0, 180.0, 270.0)
HIS_TOL = 1e-12
TIGHT_TOL = 1e-20

#: routing name -> (tip_offset, helix_turns, gravity x)
ROUTINGS = {
    "helical": (OFFSET, 1.0, GRAVITY_X),
    "straight": (OFFSET, 0.0, GRAVITY_X),
    "converging": (0.0, 0.0, GRAVITY_X),
    "straight_no_gravity": (OFFSET, 0.0, 0.0),
}

#: (case name, routing, tensions in N); the first is his program's own case
CASES = (
    ("helical_his", "helical", (15.0, 0.0, 0.0, 0.0)),
    ("helical_gravity_only", "helical", (0.0, 0.0, 0.0, 0.0)),
    ("helical_one_5N", "helical", (5.0, 0.0, 0.0, 0.0)),
    ("helical_one_20N", "helical", (20.0, 0.0, 0.0, 0.0)),
    ("helical_two_adjacent", "helical", (10.0, 5.0, 0.0, 0.0)),
    ("helical_two_opposite", "helical", (2.0, 0.0, 8.0, 0.0)),
    ("helical_three", "helical", (6.0, 3.0, 1.0, 0.0)),
    ("helical_all_equal", "helical", (4.0, 4.0, 4.0, 4.0)),
    ("straight_one_15N", "straight", (15.0, 0.0, 0.0, 0.0)),
    ("straight_two", "straight", (5.0, 3.0, 0.0, 0.0)),
    ("converging_one_15N", "converging", (15.0, 0.0, 0.0, 0.0)),
    ("converging_two", "converging", (5.0, 0.0, 0.0, 3.0)),
    ("straight_no_gravity_5N", "straight_no_gravity", (5.0, 0.0, 0.0, 0.0)),
)


def run(cmd: str, routing: str, tensions, tol: float, repeat: int = 0) -> dict:
    """One run of the adapted program; its ``key: values`` lines parsed (floats)."""
    tip_offset, turns, gx = ROUTINGS[routing]
    args = shlex.split(cmd) + [
        "--tensions",
        ",".join(repr(float(t)) for t in tensions),
        "--offset",
        repr(OFFSET),
        "--tip-offset",
        repr(tip_offset),
        "--helix-turns",
        repr(turns),
        "--gravity-x",
        repr(gx),
        "--tol",
        repr(tol),
        "--repeat",
        str(int(repeat)),
    ]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, check=False)
    if proc.returncode != 0 or "tip:" not in proc.stdout:
        raise SystemExit(f"{shlex.join(args)} failed (exit {proc.returncode}): {proc.stdout[-300:]}")
    out: dict = {"node": []}
    for line in proc.stdout.splitlines():
        key, _, values = line.partition(":")
        nums = [float(v) for v in values.split() if v != "Hz"]
        if key == "node":
            out["node"].append(nums)
        else:
            out[key.strip().replace(" ", "_").lower()] = nums
    return out


def closed_form_arc(tension: float) -> list:
    """Tip of the straight-tendon rod without gravity, one tendon at psi = 0: constant strains
    u_y = tension * offset / (E I), v_z = 1 - tension / (E A), so an exact circular arc in the x-z plane."""
    area, inertia = math.pi * RADIUS**2, math.pi * RADIUS**4 / 4
    kappa = tension * OFFSET / (E * inertia)
    vz = 1.0 - tension / (E * area)
    return [vz / kappa * (1 - math.cos(kappa * LENGTH)), 0.0, vz / kappa * math.sin(kappa * LENGTH)]


def robot_description() -> dict:
    """His robot in the robot-file keys of issue 19 (as config/robots/till_helical.yaml): a single
    robot (no platform), one leg, four helical tendons; G = E / (2 (1 + nu)) gives nu = 0.25."""
    return {
        "platform": False,
        "gravity": [GRAVITY_X, 0.0, 0.0],
        "platform_mass": 0.0,
        "legs": [
            {
                "base_angle_deg": 0.0,
                "base_radius": 0.0,
                "length": LENGTH,
                "rod_radius": RADIUS,
                "youngs_modulus": E,
                "poisson_ratio": E / (2 * G_SHEAR) - 1.0,
                "density": DENSITY,
                "tendons": [
                    {"angle_deg": a, "offset": OFFSET, "tip_offset": OFFSET, "helix_turns": 1.0}
                    for a in PSI0_DEG
                ],
            }
        ],
    }


def his_parameters() -> dict:
    """His constants under his names (Cpp_2/main.cpp)."""
    return {
        "E_pa": E,
        "G_pa": G_SHEAR,
        "rad_m": RADIUS,
        "rho_kg_m3": DENSITY,
        "L_m": LENGTH,
        "g_m_s2": [GRAVITY_X, 0.0, 0.0],
        "num_tendons": 4,
        "offset_m": OFFSET,
        "f_rad_per_m": "2 pi / L (one turn)",
        "tau_n": list(CASES[0][2]),
    }


def time_cold(cmd: str, runs: int, repeat: int) -> dict:
    """His cold solve of his helical case: ``runs`` runs of ``repeat`` solves, his std::clock rate."""
    load0 = os.getloadavg()
    rates = [run(cmd, "helical", CASES[0][2], HIS_TOL, repeat)["solution_rate"][0] for _ in range(runs)]
    per = sorted(1e3 / r for r in rates)
    return {
        "case": CASES[0][0],
        "tolerance": HIS_TOL,
        "runs": runs,
        "solves_per_run": repeat,
        "cold_ms_per_run": per,
        "cold_median_ms": statistics.median(per),
        "clock": "std::clock (process CPU time), as his Cpp_5 benchmark",
        "load_average_1_5_15_before": list(load0),
        "load_average_1_5_15_after": list(os.getloadavg()),
        "cpus": os.cpu_count(),
    }


def original_check(cmd: str, backbone) -> dict:
    """His (nearly) unmodified program, run in a scratch folder: max node distance to ``backbone``."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(shlex.split(cmd), cwd=tmp, capture_output=True, timeout=600, check=True)
        nodes = np.loadtxt(Path(tmp) / "centerline.dat").T
    diff = float(np.abs(nodes - np.asarray(backbone)).max())
    return {"case": CASES[0][0], "tolerance": TIGHT_TOL, "max_node_diff_m": diff}


def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10, 6))
    ax = fig.add_subplot(projection="3d")
    shown = [(n, r) for n, r in results.items() if not n.startswith("straight_no_gravity")]
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, len(shown)))
    for (name, rec), color in zip(shown, colors):
        b = np.asarray(rec["backbone_m"])
        style = {"helical": "-", "straight": "--", "converging": ":"}[rec["routing"]]
        ax.plot(b[:, 0], b[:, 1], b[:, 2], style, color=color, label=f"{name} {rec['tensions_n']} N")
    ax.set_xlabel("x (m, gravity)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("Till's tendon robot (his program): backbones, L = 0.5 m")
    fig.legend(fontsize=7, loc="center right")
    fig.subplots_adjust(left=0.0, right=0.74)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--peer-cmd", required=True, help="the adapted program, his 100-node grid")
    ap.add_argument("--fine-cmd", help="the same built with TILL_NODES=1000 (discretisation check)")
    ap.add_argument(
        "--original-cmd",
        help="his unmodified Cpp_2 with only the LM tolerance (1e-20) and the centerline.dat precision "
        "(17 digits) raised: its backbone is compared with the adapted copy's (his helical case)",
    )
    ap.add_argument("--out", default=str(HERE / "till_tendon_variants.json"))
    ap.add_argument("--timing-runs", type=int, default=7)
    ap.add_argument("--timing-repeat", type=int, default=100)
    args = ap.parse_args(argv)

    results = {}
    for name, routing, tensions in CASES:
        tight = run(args.peer_cmd, routing, tensions, TIGHT_TOL)
        his = run(args.peer_cmd, routing, tensions, HIS_TOL)
        tip = np.asarray(tight["tip"])
        rec = {
            "routing": routing,
            "tensions_n": list(tensions),
            "tip_m": tight["tip"],
            "tip_rotation": np.asarray(tight["tip_r"]).reshape(3, 3, order="F").tolist(),
            "residual_norm": tight["residual_norm"][0],
            "tip_his_tolerance_m": his["tip"],
            "his_tolerance_change_m": float(np.linalg.norm(np.asarray(his["tip"]) - tip)),
            "backbone_m": tight["node"],
        }
        if args.fine_cmd:
            fine = run(args.fine_cmd, routing, tensions, TIGHT_TOL)
            rec["tip_1000_nodes_m"] = fine["tip"]
            rec["discretisation_change_m"] = float(np.linalg.norm(np.asarray(fine["tip"]) - tip))
        if routing == "straight_no_gravity":
            cf = closed_form_arc(tensions[0])
            rec["closed_form_tip_m"] = cf
            rec["closed_form_diff_m"] = float(np.linalg.norm(np.asarray(cf) - tip))
        results[name] = rec
        print(
            f"{name:<24} tip {np.array2string(tip, precision=9)}  his tol: "
            f"{rec['his_tolerance_change_m']:.1e} m, grid: {rec.get('discretisation_change_m', 0):.1e} m"
        )

    doc = {
        "source": {
            "repository": "github.com/JohnDTill/ContinuumRobotExamples",
            "commit": "064f593e1ceb5c725481e3a6669bdcbe90f1e43f",
            "program": "01_Statics/06_Tendon_Robot_Variants/Cpp_2/main.cpp (helical); straight and "
            "converging routing: the same program with his routing of 05_Tendon_Robot/Cpp and of "
            "TendonRobotVariants.tex (see tests/data/make_till_tendon_variants.py)",
            "build": "g++ -O3 -march=native -DNDEBUG, his Library/ headers and bundled Eigen; outside this "
            "repository",
            "made_by": "tests/data/make_till_tendon_variants.py",
        },
        "model": "Cosserat rod (shear and extension, Kse = diag(G A, G A, E A), Kbt = diag(E I, E I, G J), "
        "J = 2 I, no shear factor) with Rucker-style tendon loads along r(s), r'(s), r''(s) and the "
        "tendon termination force and moment at the tip; rod clamped at the base (p = 0, R = I), "
        "free tip; gravity as a distributed force rho A g",
        "his_parameters": his_parameters(),
        "robot": robot_description(),
        "routings": {
            k: {"offset": OFFSET, "tip_offset": v[0], "helix_turns": v[1], "gravity": [v[2], 0.0, 0.0]}
            for k, v in ROUTINGS.items()
        },
        "conventions": {
            "frame": "his base frame = ours for a single robot with base_radius 0 and base_angle_deg 0: "
            "origin at the rod's base, z along the unloaded centreline (our body z), x = our body x "
            "(the radially outward direction of leg 0), y = z cross x",
            "tendons": "tendon k at psi = 0, 90, 180, 270 deg from body x about body z at the base "
            "(angle_deg), radius offset; helical: psi(s) = psi0 + 2 pi helix_turns s / L with "
            "helix_turns = +1 (counter-clockwise about +z going up the rod), as issue 19's formula",
            "tension_order": "his tau(0..3) = our leg0_t0..leg0_t3 (the tendons list order)",
            "gravity": "his g = +9.81 m/s^2 along base x (the rod is horizontal, hanging towards +x); "
            "ours gravity: [9.81, 0, 0] in the base frame",
            "tip": "tip_m is the backbone's end point p(L) in m in the base frame; tip_rotation R(L) "
            "maps body to base (columns = body axes)",
            "tendon_offset_vs_rod_radius": "his tendons run 15.06 mm from a 1 mm backbone (on spacer "
            "disks): offset > rod_radius, which issue 19's robot-file check refuses as written",
        },
        "solver": {
            "discretisation": "classic RK4 on 100 equally spaced nodes (99 steps) over [0, L]",
            "his_tolerance": "Levenberg-Marquardt until the squared norm of the 6 tip errors (N, N m) "
            "<= 1e-12 (|r| <= 1e-6); tip_his_tolerance_m is that answer",
            "reference_tolerance": "tip_m: the same program and grid with the squared norm <= 1e-20 "
            "(|r| <= 1e-10); tip_1000_nodes_m: also on 1000 nodes",
            "max_his_tolerance_change_m": max(r["his_tolerance_change_m"] for r in results.values()),
            "max_discretisation_change_m": max(
                (r.get("discretisation_change_m", 0.0) for r in results.values()), default=None
            ),
            "use": "compare against tip_m (or tip_1000_nodes_m; they differ by the discretisation "
            "change, far below 1e-6 L = 5e-7 m)",
        },
        "cases": results,
        "adaptation_check": (
            original_check(args.original_cmd, results[CASES[0][0]]["backbone_m"])
            if args.original_cmd
            else None
        ),
        "timing": time_cold(args.peer_cmd, args.timing_runs, args.timing_repeat),
    }
    out = Path(args.out)
    text = json.dumps(doc, indent=1)  # innermost number lists on one line each
    text = re.sub(r"\[\s+([-+0-9.eE,\s]+?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text)
    out.write_text(text + "\n")
    figure(results, out.with_suffix(".png"))
    print(
        f"wrote {out} and {out.with_suffix('.png')}; his cold solve {doc['timing']['cold_median_ms']:.2f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
