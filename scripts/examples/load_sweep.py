"""Load a sweep's results with pandas: convergence rate and median final error per estimator and noise."""

import sys

import pandas as pd

folder = sys.argv[1] if len(sys.argv) > 1 else "out/sweeps/sweep_noise"
results = pd.read_parquet(f"{folder}/results.parquet")  # one row per case
table = results.groupby(["estimator", "pixel_noise"]).agg(
    cases=("case", "size"),
    converged=("converged", "mean"),
    final_error_mm=("final_translation_error_m", lambda m: 1000 * m.median()),
)
print(table)
