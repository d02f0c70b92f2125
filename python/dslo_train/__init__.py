"""dslo_train: KITTI-format data loading, a preprocessed frame cache, the DSLO trainer
(``python -m dslo_train``) and the odometry evaluation (``python -m dslo_train.evaluate``)."""
