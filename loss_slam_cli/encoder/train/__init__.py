"""DINO self-distillation (Caron et al. 2021) for the project's own ViT: multi-crop views, the projection
head, the centred/sharpened cross-entropy loss, the schedules and a seeded, resumable trainer."""
