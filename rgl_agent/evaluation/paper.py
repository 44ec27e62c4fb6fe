"""The paper's numbers: Table 1 of Chen et al. 2020 (circle crossing, 5 humans, invisible robot, 500
test cases; mean and std over five training seeds) and its planning-budget result. See
``docs/results.md``."""

from __future__ import annotations

#: row -> metric -> (mean, std or None)
TABLE1 = {
    "orca": {"success": (0.43, None), "collision": (0.57, None), "extra_time": (2.93, None),
             "avg_return": (0.081, None), "max_diff": (0.604, None)},
    "lm-sarl-linear": {"success": (0.90, 0.02), "collision": (0.09, 0.02), "extra_time": (3.15, 0.24),
                       "avg_return": (0.506, 0.018), "max_diff": (0.179, None)},
    "rgl-linear": {"success": (0.92, 0.02), "collision": (0.04, 0.03), "extra_time": (2.35, 0.13),
                   "avg_return": (0.541, 0.014), "max_diff": (0.144, None)},
    "mp-rgl-onestep": {"success": (0.93, 0.02), "collision": (0.03, 0.02), "extra_time": (2.15, 0.13),
                       "avg_return": (0.551, 0.025), "max_diff": (0.134, None)},
    "mp-rgl-multistep": {"success": (0.96, 0.02), "collision": (0.02, 0.01), "extra_time": (1.86, 0.07),
                         "avg_return": (0.591, 0.009), "max_diff": (0.094, None)},
}

#: Planning budget: MP-RGL-Onestep checkpoints tested with d=2, w=2.
PLANNING = {("mp-rgl-onestep", 1, 1): {"extra_time": 2.15, "avg_return": 0.551},
            ("mp-rgl-onestep", 2, 2): {"extra_time": 2.06, "avg_return": 0.572}}
