"""Learned schedulers: their configuration, training (PPO, behaviour cloning, DAgger) and
loading. One concept per module, bottom up:

=====================  =====================================================================
``schema``             config fields declared once: metadata, checks, TOML tables, flags
``config``             :class:`TrainConfig` (every field with its metadata) and its checks
``config_files``       the per-task TOML files and ``--config FILE``
``features``           the advice features (the greedy's proposal, the planner's candidates)
``pipeline``           advice, masked-argmax decoding, surfacing events, shield: shared by
                       the loaded model and training
``teacher``            the teacher, its parameter search, the difference reward's reference
``env``                the training env: the vector env under one wrapper per job
``policy``             :class:`ModelPolicy`, a trained model as a policy
``artifacts``          checkpoints and model files, the run metadata, checksums and layout
                       fingerprints, loading, the shipped models
``model``              a fresh SB3 network of the config's scheduler
``decentralized``      the factorized actor (one CAUV actor, one FAUV actor for all FAUVs)
``distill``            behaviour cloning (the warm start) and DAgger distillation
``ppo``                PPO training with checkpoints and resume
``plan``, ``run``      a run checked before any output (:func:`prepare`), then :func:`train`
=====================  =====================================================================

Importing this package registers the shipped models (``pretrained``,
``pretrained-decentralized``) and model files (``PATH.zip``) with
:func:`agents.evaluation.make_policy`. SB3 and torch are imported inside functions
(``agents.learned.decentralized`` excepted): ``import agents`` does not import torch.
The DAgger loop is :func:`agents.learned.distill.distill` (not re-exported here: the name
is its module's).
"""

from __future__ import annotations

from .artifacts import (
    PRETRAINED,
    PRETRAINED_DIR,
    env_arguments_of,
    latest_checkpoint,
    load_policy,
    model_meta,
    obs_fingerprint,
    pretrained_path,
    training_seed_range,
    weights_checksum,
)
from .config import SEED_STRIDE, TrainConfig
from .config_files import CONFIG_DIR, read_config_file, task_train_config, train_config_path
from .distill import teacher_data, warm_start
from .env import TrainingVectorEnv
from .features import advice_columns, advice_features, advice_size
from .pipeline import ActionPipeline
from .plan import TrainResult, prepare
from .policy import ModelPolicy
from .run import train
from .teacher import reference_policy, search_teacher, teacher_policy

__all__ = ["TrainConfig", "TrainingVectorEnv", "train", "prepare", "TrainResult", "warm_start",
           "teacher_data", "load_policy", "ModelPolicy", "ActionPipeline", "latest_checkpoint",
           "model_meta", "env_arguments_of", "training_seed_range", "weights_checksum",
           "obs_fingerprint", "SEED_STRIDE", "task_train_config", "train_config_path",
           "read_config_file", "CONFIG_DIR", "pretrained_path", "PRETRAINED", "PRETRAINED_DIR",
           "search_teacher", "advice_features", "advice_columns", "advice_size", "reference_policy",
           "teacher_policy"]
