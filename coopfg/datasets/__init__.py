"""Recorded data: loaders that turn real recordings into coopfg's structures.

- :mod:`coopfg.datasets.mrclam`: UTIAS MR.CLAM (five robots, Vicon truth, camera ranges
  between robots), any directory in that format, any pair of robots;
- :mod:`coopfg.datasets.plaza`: the Plaza range-only datasets shipped in the gtsam wheel.

A missing or malformed file raises :class:`DatasetError` naming the file and the line.
"""

from coopfg.datasets.io import DatasetError, Recording, Track

__all__ = ["DatasetError", "Recording", "Track"]
