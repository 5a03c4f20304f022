"""numpy-only core: occupancy maps, the signed distance field and SE(2) geometry.

Nothing here imports gtsam, rerun, matplotlib or the CLI (enforced by import-linter in the tests).
"""
