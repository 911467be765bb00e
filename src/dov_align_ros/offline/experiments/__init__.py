"""The paper's experiments (Tables 2-5, Figs. 14-17) on the simulator, printed beside the paper's numbers.

Experiments drive the same :class:`~dov_align_ros.core.pipeline.AlignmentPipeline` as the node and replay;
the simulator (``imu_sim_ros``) provides the truth, written independently of the estimator.
"""
