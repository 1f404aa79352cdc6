"""gait_support: which muscles hold a walking person up.

Per frame, the vertical ground-reaction force is decomposed into the contributions of each muscle,
gravity, velocity (centrifugal and Coriolis) forces, ligaments and other actuators, after
Anderson & Pandy (2003), J. Biomech. 36, 2003. The core (model, decomposition, file formats) has no
ROS import; the nodes in ``gait_support.nodes`` adapt it to ROS 2 topics.
"""
__version__ = "0.1.0"
