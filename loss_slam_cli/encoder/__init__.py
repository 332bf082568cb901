"""DINO ViT encoder, weight resolution, descriptor extraction and the feature store."""
