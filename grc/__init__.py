"""grc: execute cost-space paths in deformable environments with the Gradient Rejection Controller.

The library is importable without click, pymunk, OpenCV's GUI, matplotlib or ROS; see
grc/README.md for which modules may touch the outside world.
"""

__version__ = "0.1.0"
