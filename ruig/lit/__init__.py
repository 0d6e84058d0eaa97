"""Training (Lightning) and checkpoint loading. ``load_restorer`` does not import Lightning:
``RestorerModule`` is imported on first use."""

from ruig.lit.checkpoint import load_restorer, read_checkpoint

__all__ = ["RestorerModule", "load_restorer", "read_checkpoint"]


def __getattr__(name: str):
    if name == "RestorerModule":
        from ruig.lit.module import RestorerModule

        return RestorerModule
    raise AttributeError(f"module 'ruig.lit' has no attribute {name!r}")
