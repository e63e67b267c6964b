"""tsgrasp: real-time 6-DOF grasp synthesis from depth video with 4-D sparse convolution."""

__version__ = "0.1.0"
