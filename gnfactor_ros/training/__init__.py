"""Training and evaluation from demo bags: dataset cache, augmentation, trainer, evaluation."""
