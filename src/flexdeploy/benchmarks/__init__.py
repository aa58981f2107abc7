"""Embedded configurations: the paper's Table 1 benchmark and its presets."""
