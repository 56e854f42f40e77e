"""Training: the run's configuration (`TrainConfig`), the loop (`train`) and its runtime (DDP, checkpoints)."""

from mojito.training.config import TrainConfig, derive_seed, lr_at
from mojito.training.loop import GlobalBatchOrder, TrainResult, train
from mojito.training.ema import WeightAverage
from mojito.training.runtime import CHECKPOINT, Distributed, save_atomic, seed_everything, setup_distributed

__all__ = ["CHECKPOINT", "Distributed", "GlobalBatchOrder", "TrainConfig", "TrainResult", "WeightAverage",
           "derive_seed", "lr_at", "save_atomic", "seed_everything", "setup_distributed", "train"]
