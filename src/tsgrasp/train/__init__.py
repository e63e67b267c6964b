"""Training: presets, the trainer (single process or DDP under torchrun), checkpoints."""
