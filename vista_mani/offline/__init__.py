"""Offline pipelines: data for models, training, calibration and measurements that write files under
``vista_mani/data/models/`` or docs pages. Runtime code (envs, agents, eval) never imports this package."""
