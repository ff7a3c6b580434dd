"""Pillow renderers that draw planned or executed trajectories as frames, GIFs and strips."""
