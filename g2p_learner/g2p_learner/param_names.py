"""The learner's parameters in groups: the ROS name (``maps.hidden``) of each setting.

The settings are the fields of :class:`g2p_learner.session.LearnerConfig`; over ROS (and in
config/learner.yaml, where YAML nests them) they are named by group, as below. Settings not
listed keep their field name at the top level (``seed``, ``trial_duration``, ``preset``, ...).
The in-process tools (``pipeline --set``, ``g2p_train_offline -p``) take either name.
"""
from __future__ import annotations

GROUPS: dict[str, dict[str, str]] = {
    "babbling": {
        "babble_low": "low",
        "babble_high": "high",
        "babble_scale": "scale",
        "babble_hold": "hold",
        "babble_hold_min": "hold_min",
        "babble_hold_max": "hold_max",
        "babble_hold_mean": "hold_mean",
    },
    "data": {
        "lag_ticks": "lag_ticks",
        "limit_margin": "limit_margin",
        "smooth_window": "smooth_window",
        "smooth_order": "smooth_order",
        "weighting": "weighting",
        "weighting_half_life": "weighting_half_life",
        "weighting_floor": "weighting_floor",
        "babble_weight": "babble_weight",
    },
    "delay": {
        "delay_ticks": "ticks",
    },
    "maps": {
        "hidden": "hidden",
        "ensemble": "ensemble",
        "hidden_activation": "hidden_activation",
        "output_activation": "output_activation",
        "learning_rate": "learning_rate",
        "batch_size": "batch_size",
        "weight_decay": "weight_decay",
        "clip_inputs": "clip_inputs",
        "clip_quantile": "clip_quantile",
    },
    "training": {
        "learning_rate_refine": "learning_rate_refine",
        "learning_rate_refine_after": "learning_rate_refine_after",
        "epochs_babble": "epochs_babble",
        "min_steps_babble": "min_steps_babble",
        "epochs_refine": "epochs_refine",
        "max_steps_refine": "max_steps_refine",
        "min_steps_refine": "min_steps_refine",
        "babble_prior": "babble_prior",
        "babble_decay": "babble_decay",
        "train_threads": "threads",
        "train_threads_paused": "threads_paused",
    },
    "feedback": {
        "feedback": "enabled",
        "measured_position": "measured_position",
        "kp": "kp",
        "kv": "kv",
        "ki": "ki",
        "ki_after": "ki_after",
        "integral_limit": "integral_limit",
        "velocity_cutoff_hz": "velocity_cutoff_hz",
        "start_blend": "start_blend",
        "end_blend": "end_blend",
    },
    "recovery": {
        "recover": "enabled",
        "stuck_error": "stuck_error",
        "stuck_time": "stuck_time",
        "recover_max": "max_s",
    },
    "shaping": {
        "monotone_steps": "monotone_steps",
        "monotone_above": "monotone_above",
        "cocontract": "cocontract",
        "cocontract_ridge": "cocontract_ridge",
    },
    "task_memory": {
        "task_memory_gain": "gain",
        "task_memory_after": "after",
        "task_memory_lead": "lead",
        "task_memory_leak": "leak",
        "task_memory_smooth": "smooth",
    },
    "conditions": {
        "contexts": "enabled",
        "context_ratio": "ratio",
        "context_share": "share",
        "context_share_trials": "share_trials",
        "context_young_steps": "young_steps",
        "context_check_s": "check_s",
        "max_contexts": "max",
        "context_memory": "memory",
        "context_rmse_ratio": "rmse_ratio",
        "context_keep_babble": "keep_babble",
        "context_rmse_change": "rmse_change",
        "context_learning_rate_after": "learning_rate_after",
    },
}
"""group -> {field name: name in the group}."""

GROUP_DOCS: dict[str, str] = {
    "babbling": "motor babbling: random activations held for random times",
    "data": "the data set: pairing lag, kinematics estimation (Savitzky-Golay), sample weights",
    "delay": "command delay estimation from babbling (g2p_learner.delay)",
    "maps": "the per-leg networks",
    "training": "how the maps are trained after babbling and after each trial",
    "feedback": "position-error feedback through the maps in trials",
    "recovery": "stuck-leg recovery in trials",
    "shaping": "answer shaping: monotone hold and nearest non-negative tensions",
    "task_memory": "trial-to-trial feedforward by phase of the cycle (g2p_learner.task_memory)",
    "conditions": "the condition library: one set of maps per plant condition (g2p_learner.contexts)",
}

PARAM_NAMES: dict[str, str] = {f: f"{g}.{n}" for g, names in GROUPS.items() for f, n in names.items()}
"""field name -> ROS parameter name."""
FIELD_NAMES: dict[str, str] = {p: f for f, p in PARAM_NAMES.items()}
"""ROS parameter name -> field name."""


def param_name(field: str) -> str:
    """The ROS parameter name of a setting (its field name when it is in no group)."""
    return PARAM_NAMES.get(field, field)


def field_name(name: str) -> str:
    """The field of a setting given by its ROS name or its field name (unknown names as given)."""
    return FIELD_NAMES.get(name, name)


def flatten(values: dict, prefix: str = "") -> dict:
    """Nested YAML groups (``{maps: {hidden: 6}}``) as dotted names (``{"maps.hidden": 6}``), as ROS reads them."""
    out = {}
    for k, v in values.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


__all__ = ["FIELD_NAMES", "GROUPS", "GROUP_DOCS", "PARAM_NAMES", "field_name", "flatten", "param_name"]
