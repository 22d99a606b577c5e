"""The paper's reference numbers, written here once: the seed paper, *A Data-driven quasi inverse static
model of a parallel continuum robot* (GVS / SoRoSim model + ANN inverse), its section on the ANN.

Read by the benchmarks (``pcr bench statics``, ``pcr bench ann``) and by learning (training summary,
plots, evaluation report), which therefore need not import the benchmark package.
"""

from __future__ import annotations

#: Mean and standard deviation over 100 samples of one SoRoSim static solve and of one ANN query (s),
#: the resulting speed-up (0.256 / 0.014 = 18x), and the training result (validation MSE in N^2 at the
#: best epoch).
PAPER = {
    "sorosim_solve_s": {"mean": 0.256, "std": 0.470},
    "ann_query_s": {"mean": 0.014, "std": 0.007},
    "speedup": 18.0,
    "val_mse_n2": 0.62467,
    "best_epoch": 62,
}
#: the paper's SoRoSim static solve (s): mean and std (``pcr bench statics`` JSON key
#: ``paper_reference_s``)
PAPER_SOLVE_S = PAPER["sorosim_solve_s"]


def paper_timing_record() -> dict:
    """The paper's timing figures in the flat form of the evaluation report (s)."""
    return {
        "physics_mean_s": PAPER["sorosim_solve_s"]["mean"],
        "physics_std_s": PAPER["sorosim_solve_s"]["std"],
        "ann_mean_s": PAPER["ann_query_s"]["mean"],
        "ann_std_s": PAPER["ann_query_s"]["std"],
    }
