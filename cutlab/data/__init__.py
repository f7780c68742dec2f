"""Loading preprocessed blocks for training (torch datasets over ``pre-<hash>/`` folders)."""

from cutlab.data.windows import BlockDataset, window_starts

__all__ = ["BlockDataset", "window_starts"]
