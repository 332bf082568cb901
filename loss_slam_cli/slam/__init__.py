"""The back end: iSAM2 over poses and object landmarks with unknown data association (docs/slam.md).

run.py (the stage over a dataset and a run folder) -> keyframe_loop.py (per keyframe: odometry, gates,
factors, one iSAM2 update) using odometry_source.py, association.py (+ spatial_index.py), factors.py
(plain, max-mixture and EM factors), noise_model.py, graph.py (iSAM2), landmark_map.py; then outputs.py,
da_quality.py, accuracy.py, summary.py; experiment.py is the noise sweep.
"""
