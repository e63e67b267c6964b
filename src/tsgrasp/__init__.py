"""tsgrasp: real-time 6-DOF grasp synthesis from depth video with 4-D sparse convolution."""

__version__ = "0.1.0"


def __getattr__(name: str):
    # lazy, so `import tsgrasp` (and the CLI's --help) does not pay for torch and the models
    if name == "load_pretrained":
        from .model.pretrained import load_pretrained

        return load_pretrained
    if name == "GraspDetector":
        from .stream import GraspDetector

        return GraspDetector
    raise AttributeError(f"module 'tsgrasp' has no attribute {name!r}")
