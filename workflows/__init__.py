"""Workflows that tie the stages together, driven by make targets (see the README):

- ``workflows/Snakefile`` + ``cases.py``: the CFD-DEM sweep of a rig and its fit (``make machine-functions``);
- ``validate.py``: every shipped validation set -> docs/validation.md (``make validate``);
- ``bench.py``: cost and error of every stage, the speed-accuracy chart (``make bench``).
"""
