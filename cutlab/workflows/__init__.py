"""The workflows: each long command's one library call, built from the stages below it.

collect, demo, improve (the flywheel), replay, the evaluation campaign and training runs, over the
re-runnable steps of :mod:`cutlab.workflows.steps` (docs/architecture.md).
"""
