"""vad: teach robots expressive functional motion in Valence-Arousal-Dominance space.

Importing this package imports nothing heavy (no torch, casadi or h5py): ``vad --help`` stays instant.
"""

__version__ = "0.1.0"
