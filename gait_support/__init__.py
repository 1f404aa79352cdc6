"""gait_support: which muscles hold a walking person up.

Per frame, the vertical ground-reaction force is decomposed into the contributions of each muscle,
gravity, velocity (centrifugal and Coriolis) forces, ligaments and other actuators, after
Anderson & Pandy (2003), J. Biomech. 36, 2003. The core (model, decomposition, file formats) has no
ROS import; the nodes in ``gait_support.nodes`` adapt it to ROS 2 topics.
"""
import os as _os

# Per-frame work is small matrices (≤ 100 × 100): BLAS threads only contend with each other and
# with the other nodes (a LAPACK call on a 30 × 30 matrix went from ~40 µs to ~3 ms with two
# OpenBLAS threads on a busy 2-core machine). Takes effect when gait_support is imported before
# numpy; an explicit setting wins.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_v, "1")

__version__ = "0.1.0"
