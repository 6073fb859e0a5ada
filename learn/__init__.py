"""Learned constraint checking: dataset, MLP, training and calibration, planner-facing checker."""

from learn.checker import THRESHOLD_NAMES, LearnedChecker, resolve_threshold
from learn.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from learn.dataset import SOURCES, Dataset, DatasetConfig, generate_dataset
from learn.metrics import (
    auroc,
    evaluate,
    fpr_threshold,
    per_source,
    rates,
    recall_threshold,
    sweep_f1_threshold,
)
from learn.model import FEATURES, RESIDUAL_TARGETS, CheckerNet, NetConfig
from learn.report import format_metrics, plot_roc
from learn.train import TrainConfig, TrainResult, train

__all__ = [
    "FEATURES",
    "RESIDUAL_TARGETS",
    "SOURCES",
    "THRESHOLD_NAMES",
    "CheckerNet",
    "Checkpoint",
    "Dataset",
    "DatasetConfig",
    "LearnedChecker",
    "NetConfig",
    "TrainConfig",
    "TrainResult",
    "auroc",
    "evaluate",
    "format_metrics",
    "fpr_threshold",
    "generate_dataset",
    "load_checkpoint",
    "per_source",
    "plot_roc",
    "rates",
    "recall_threshold",
    "resolve_threshold",
    "save_checkpoint",
    "sweep_f1_threshold",
    "train",
]
