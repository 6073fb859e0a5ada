"""The paper's numbers (``../shared/reference/manip4care-plus-paper.md``), set beside ours.

Success counts are ``(solved, trials)``, statistics ``(mean, std)``; ``None`` where the paper
gives nothing (its "N/A" included). Keys are our scene names and planner labels.
"""

from __future__ import annotations

Count = tuple[int, int]
MeanStd = tuple[float, float]

# §V-A: analytical Constraint-RRTConnect, 50 trials per posture.
ANALYTICAL_50: dict[str, dict[str, object]] = {
    "supine": {
        "success": (50, 50),
        "initial_planning_time_s": (0.085, 0.032),
        "contact_pos_error_m": (0.00205, 0.00083),
        "contact_rot_error_rad": (0.0674, 0.0241),
        "projection_success_rate": 0.03,
    },
    "seated": {
        "success": (45, 50),
        "initial_planning_time_s": (0.379, 1.655),
        "contact_pos_error_m": (0.00176, 0.00069),
        "contact_rot_error_rad": (0.0593, 0.0294),
        "projection_success_rate": 0.02,
    },
}

# §V-A: the paper's sampler (uniform robot angles, projected) while collecting 5,000 positives.
PROJECTION_ATTEMPTS: dict[str, dict[str, int]] = {
    "supine": {"attempts": 12692, "valid": 5000, "state_invalid": 7623, "not_converged": 69},
    "seated": {"attempts": 18598, "valid": 5000, "state_invalid": 13414, "not_converged": 184},
}

# Table II: 5 trials per posture. Keys: task success, initial-plan success, initial planning
# time [s], end-effector move distance [m], contact position error [m].
TABLE_II: dict[tuple[str, str], dict[str, object]] = {
    ("crrtc", "supine"): {
        "task_success": (5, 5),
        "initial_plan_success": (5, 5),
        "initial_planning_time_s": (0.059, 0.011),
        "ee_move_distance_m": (0.181, 0.053),
        "contact_pos_error_m": (0.00213, 0.00033),
    },
    ("crrtc", "seated"): {
        "task_success": (5, 5),
        "initial_plan_success": (5, 5),
        "initial_planning_time_s": (0.074, 0.059),
        "ee_move_distance_m": (0.111, 0.049),
        "contact_pos_error_m": (0.00158, 0.00036),
    },
    ("learned-filter", "supine"): {
        "task_success": (4, 5),
        "initial_plan_success": (3, 5),
        "initial_planning_time_s": (11.495, 14.774),
        "ee_move_distance_m": (0.285, 0.136),
        "contact_pos_error_m": (0.00183, 0.00048),
    },
    ("learned-filter", "seated"): {
        "task_success": (4, 5),
        "initial_plan_success": (5, 5),
        "initial_planning_time_s": (0.131, 0.138),
        "ee_move_distance_m": (0.224, 0.106),
        "contact_pos_error_m": (0.00195, 0.00044),
    },
    ("mppi", "supine"): {
        "task_success": (4, 5),
        "initial_plan_success": None,
        "initial_planning_time_s": (6.064, 2.086),
        "ee_move_distance_m": (0.244, 0.121),
        "contact_pos_error_m": (0.00196, 0.00047),
    },
    ("mppi", "seated"): {
        "task_success": (5, 5),
        "initial_plan_success": None,
        "initial_planning_time_s": (8.570, 9.668),
        "ee_move_distance_m": (0.232, 0.144),
        "contact_pos_error_m": (0.00179, 0.00060),
    },
}

# §V-C, large-motion stress test: the top 2 of 20 candidate goals per posture.
STRESS_DISPLACEMENT_M: dict[str, MeanStd | None] = {"supine": (0.385, 0.006), "seated": None}
STRESS: dict[tuple[str, str], dict[str, object]] = {
    ("crrtc", "supine"): {"task_success": (1, 2), "initial_planning_time_s": (0.113, 0.030)},
    ("crrtc", "seated"): {"task_success": (2, 2), "initial_planning_time_s": (0.071, 0.002)},
    ("mppi", "supine"): {"task_success": (1, 2), "initial_planning_time_s": (15.377, 7.368)},
    ("mppi", "seated"): {"task_success": (2, 2), "initial_planning_time_s": (7.268, 0.239)},
    ("learned-filter", "supine"): {"task_success": (0, 2), "initial_planning_time_s": None},
    ("learned-filter", "seated"): {"task_success": (2, 2), "initial_planning_time_s": None},
}

# §V-B and Table I: the checker over the 60,000-state dataset at the F1 threshold (0.77), and
# the recall-calibrated threshold of §V-D (0.58: recall 0.98, FPR 0.17).
CHECKER: dict[str, dict[str, float]] = {
    "f1": {
        "threshold": 0.77,
        "accuracy": 0.9047,
        "precision": 0.6883,
        "recall": 0.7827,
        "fpr": 0.0709,
        "auroc": 0.959,
    },
    "recall": {"threshold": 0.58, "recall": 0.98, "fpr": 0.17},
}
# Table I, at the F1 threshold: samples, accuracy, and recall (positives) or FPR (negatives).
TABLE_I: dict[str, dict[str, float]] = {
    "projected": {"samples": 10000, "accuracy": 0.783, "recall": 0.783},
    "failed_projection": {"samples": 10000, "accuracy": 0.987, "fpr": 0.013},
    "hard_negative": {"samples": 20000, "accuracy": 0.829, "fpr": 0.171},
    "uniform": {"samples": 20000, "accuracy": 1.000, "fpr": 0.000},
}
# §V-D: correlation of the validity probability with the contact errors.
PROBABILITY_RESIDUAL_CORRELATION: dict[str, float] = {"pos": -0.529, "rot": -0.544}

# Table III: the on-policy recall checkpoint, 50 trials per posture, executed.
TABLE_III: dict[str, dict[str, object]] = {
    "supine": {
        "task_success": (18, 50),
        "initial_plan_success": (50, 50),
        "initial_planning_time_s": (0.188, 0.009),
        "ee_move_distance_m": (0.715, 0.064),
    },
    "seated": {
        "task_success": (50, 50),
        "initial_plan_success": (50, 50),
        "initial_planning_time_s": (0.054, 0.000),
        "ee_move_distance_m": (0.123, 0.000),
    },
}
