"""Block preprocessing: a dataset version -> model-ready blocks under ``datasets/NAME/vK/pre-<hash>/``.

See :func:`cutlab.preprocess.run.preprocess` and docs/architecture.md, "Data flow".
"""

from cutlab.preprocess.run import PreprocessConfig, preprocess

__all__ = ["PreprocessConfig", "preprocess"]
